"""Generate the DJI Matrice 100 + Zenmuse Z3 model (m100.urdf and meshes/*.obj) from params.toml.

    python assets/m100/build_m100.py            # rewrite assets/m100/m100.urdf and assets/m100/meshes/
    python assets/m100/build_m100.py --out DIR  # write DIR/m100.urdf and DIR/meshes/ instead

Every physical number (mass, inertia, wheelbase, centre size, landing-gear height, rotor height,
propeller diameter, gimbal limits and mount) comes from params.toml through
``scmp_sim.sim.airframe.load_airframe``. The constants below are *visual* sizes only (tube radii,
motor size, camera box, skid spacing) chosen from photos so the model looks like an M100; none of
them changes the mass or the inertia. The skid spacing and length also set the collision skids,
i.e. the footprint the model stands on.

Frames: body FLU (x forward, y left, z up), origin = frame centre = centre of mass.
Gimbal: yaw about +z (positive = camera pans left, counter-clockwise seen from above); pitch about
-y so that a positive angle tilts the optical axis UP (0 = level, -pi/2 = straight down).
camera_link: +x is the optical axis (forward when both joints are 0), +z up, +y left.

The output is deterministic: the same params.toml gives byte-identical files.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent
# this checkout's package, not another one installed: the script builds from the params.toml rules
# of the code beside it
sys.path.insert(0, str(HERE.parents[1]))
from scmp_sim.errors import USER_ERRORS  # noqa: E402
from scmp_sim.sim.airframe import load_airframe  # noqa: E402

URDF_NAME = "m100.urdf"
FLIGHT_URDF_NAME = "m100_flight.urdf"
MESH_DIR = "meshes"
DIGITS = 5          # OBJ coordinates to 10 um: plenty for a visual, keeps the files small
SECTIONS = 16       # facets on every cylinder

# ---- visual-only sizes (m), estimates from photos; no mass or inertia depends on them ----------
ARM_RADIUS = 0.012          # carbon arm tube
ARM_ROOT_FRACTION = 0.45    # arm tubes start this far out along the centre box half-diagonal
MOTOR_RADIUS = 0.021        # DJI 3510 stator bell, ~42 mm across
MOTOR_BOTTOM = -0.015       # motor bell bottom below the arm axis (arm axis at z = 0)
PROP_THICKNESS = 0.004      # the propeller "disc"
HUB_RADIUS = 0.012
LEG_RADIUS = 0.008          # landing-gear struts
SKID_RADIUS = 0.010         # skid tubes (and the half-height of the collision skid boxes)
SKID_Y = 0.19               # skids at y = +-SKID_Y (sets the standing footprint)
SKID_LENGTH = 0.34          # skid tube length along x (sets the standing footprint)
FOOT_LENGTH = 0.02          # collision: a short box under each end of each skid (see build_urdf)
LEG_TOP_X = 0.07            # struts leave the frame bottom at x = +-LEG_TOP_X ...
LEG_TOP_Y = 0.11            # ... y = +-LEG_TOP_Y ...
LEG_FOOT_X = 0.09           # ... and meet the skid at x = +-LEG_FOOT_X
CAMERA_BOX = (0.07, 0.065, 0.06)    # Z3 camera head (x, y, z), centred on the pitch axis
LENS_RADIUS = 0.022
LENS_LENGTH = 0.02
YOKE_THICKNESS = 0.006
YOKE_GAP = 0.006            # between the camera head and the yoke side plates

# ---- simulation-only values (not physical data; see README) -------------------------------------
TINY_MASS = 1e-3            # kg: rotor, gimbal and camera links are frames, not masses
TINY_INERTIA = 1e-6         # kg m^2
GIMBAL_EFFORT = 1.0         # N m: URDF needs an effort limit; the Z3's motor torque is not published

# colours (r, g, b, a)
COLOURS = {
    "body": (0.22, 0.22, 0.24, 1.0),
    "arms": (0.10, 0.10, 0.10, 1.0),
    "gear": (0.75, 0.75, 0.75, 1.0),
    "prop_front": (0.75, 0.15, 0.12, 1.0),   # front propellers red, as on DJI's orientation cues
    "prop_rear": (0.15, 0.15, 0.15, 1.0),
    "yoke": (0.55, 0.55, 0.58, 1.0),
    "camera": (0.12, 0.12, 0.13, 1.0),
}

# Rotor i: (sign x, sign y, spin seen from above). X layout, FLU body frame.
ROTORS = [(+1, -1, "CCW", "front-right"), (-1, +1, "CCW", "rear-left"),
          (+1, +1, "CW", "front-left"), (-1, -1, "CW", "rear-right")]


def rotor_positions(af) -> list[tuple[float, float, float]]:
    d = af.body.arm_length_m / math.sqrt(2.0)
    return [(sx * d, sy * d, af.body.rotor_height_m) for sx, sy, _, _ in ROTORS]


# ---- meshes --------------------------------------------------------------------------------------

def _tube(p0, p1, radius) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=radius, segment=np.array([p0, p1], dtype=float), sections=SECTIONS)


def _box(size, centre=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=size)
    m.apply_translation(centre)
    return m


def _cat(parts) -> trimesh.Trimesh:
    return trimesh.util.concatenate(parts)


def build_meshes(af) -> dict[str, trimesh.Trimesh]:
    b = af.body
    sx, sy, sz = b.centre_size_m
    half_diag = 0.5 * math.hypot(sx, sy)
    meshes: dict[str, trimesh.Trimesh] = {}

    # centre frame + battery compartment: a box, with a low round top cover
    cover = trimesh.creation.cylinder(radius=0.4 * min(sx, sy), height=0.02, sections=SECTIONS * 2)
    cover.apply_translation((0.0, 0.0, sz / 2 + 0.01))
    meshes["body"] = _cat([_box(b.centre_size_m), cover])

    # four arm tubes on the diagonals (arm axis at z = 0) and the motor bells up to the prop plane
    parts = []
    for x, y, z in rotor_positions(af):
        u = np.array([x, y]) / math.hypot(x, y)
        root = ARM_ROOT_FRACTION * half_diag
        parts.append(_tube((u[0] * root, u[1] * root, 0.0), (x, y, 0.0), ARM_RADIUS))
        parts.append(_tube((x, y, MOTOR_BOTTOM), (x, y, z - PROP_THICKNESS / 2), MOTOR_RADIUS))
    meshes["arms"] = _cat(parts)

    # landing gear: per side two splayed struts from the frame bottom to a skid along x
    z_top = -sz / 2
    z_skid = -b.landing_gear_height_m + SKID_RADIUS         # skid axis: bottom at -landing_gear_height
    parts = []
    for side in (+1, -1):
        for fx in (+1, -1):
            parts.append(_tube((fx * LEG_TOP_X, side * LEG_TOP_Y, z_top),
                               (fx * LEG_FOOT_X, side * SKID_Y, z_skid), LEG_RADIUS))
        parts.append(_tube((-SKID_LENGTH / 2, side * SKID_Y, z_skid),
                           (SKID_LENGTH / 2, side * SKID_Y, z_skid), SKID_RADIUS))
    meshes["gear"] = _cat(parts)

    # propeller: a thin disc of the propeller diameter with a hub, centred on the rotor frame
    disc = trimesh.creation.cylinder(radius=af.rotor.propeller_diameter_m / 2, height=PROP_THICKNESS,
                                     sections=SECTIONS * 2)
    hub = trimesh.creation.cylinder(radius=HUB_RADIUS, height=3 * PROP_THICKNESS, sections=SECTIONS)
    meshes["propeller"] = _cat([disc, hub])

    # gimbal yoke in the gimbal_yaw frame (origin on the pitch axis): a top bar under the frame
    # bottom and two side plates down to the pitch axis, plus the pitch-axis bosses
    cx, cy, _ = CAMERA_BOX
    top = z_top - af.gimbal.mount_offset_m[2]             # the frame bottom, in this frame
    plate_y = cy / 2 + YOKE_GAP + YOKE_THICKNESS / 2
    bar_z = top - YOKE_THICKNESS / 2
    parts = [_box((0.4 * cx, 2 * plate_y + YOKE_THICKNESS, YOKE_THICKNESS), (0.0, 0.0, bar_z))]
    for s in (+1, -1):
        parts.append(_box((0.4 * cx, YOKE_THICKNESS, bar_z), (0.0, s * plate_y, bar_z / 2)))
        parts.append(_tube((0.0, s * (plate_y - YOKE_THICKNESS / 2 - YOKE_GAP), 0.0),
                           (0.0, s * (plate_y + YOKE_THICKNESS), 0.0), 0.012))
    meshes["gimbal_yoke"] = _cat(parts)

    # Z3 camera head in the gimbal_pitch frame: a box centred on the pitch axis, lens along +x
    lens = _tube((cx / 2, 0.0, 0.0), (cx / 2 + LENS_LENGTH, 0.0, 0.0), LENS_RADIUS)
    meshes["camera"] = _cat([_box(CAMERA_BOX), lens])
    return meshes


def obj_text(name: str, mesh: trimesh.Trimesh) -> str:
    body = trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_color=False,
                                           include_texture=False, digits=DIGITS, header=None)
    body = body.replace(f"-{0:.{DIGITS}f}", f"{0:.{DIGITS}f}")  # no negative zeros
    return (f"# {name}.obj: DJI Matrice 100 low-poly visual, generated by build_m100.py from params.toml;"
            f" do not edit by hand\n{body.rstrip()}\n")


# ---- URDF ----------------------------------------------------------------------------------------

def _f(v: float) -> str:
    s = f"{float(v):.9g}"
    return "0" if s in ("-0", "0") else s


def _v(vals) -> str:
    return " ".join(_f(x) for x in vals)


def _rgba(name: str) -> str:
    return f'<material name="{name}"><color rgba="{_v(COLOURS[name])}"/></material>'


def _inertial(mass, ixx, iyy, izz) -> list[str]:
    return ["    <inertial>",
            '      <origin xyz="0 0 0" rpy="0 0 0"/>',
            f'      <mass value="{_f(mass)}"/>',
            f'      <inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" izz="{_f(izz)}"/>',
            "    </inertial>"]


def _mesh_visual(name: str, colour: str) -> list[str]:
    return ["    <visual>",
            '      <origin xyz="0 0 0" rpy="0 0 0"/>',
            f'      <geometry><mesh filename="{MESH_DIR}/{name}.obj" scale="1 1 1"/></geometry>',
            f"      {_rgba(colour)}",
            "    </visual>"]


def _box_collision(size, centre) -> list[str]:
    return ["    <collision>",
            f'      <origin xyz="{_v(centre)}" rpy="0 0 0"/>',
            f'      <geometry><box size="{_v(size)}"/></geometry>',
            "    </collision>"]


def _limit(lo_deg: float, hi_deg: float, rate: float) -> str:
    return (f'    <limit lower="{_f(math.radians(lo_deg))}" upper="{_f(math.radians(hi_deg))}"'
            f' effort="{_f(GIMBAL_EFFORT)}" velocity="{_f(rate)}"/>')


def _tiny_link(name: str, visual: list[str] | None = None) -> list[str]:
    return ([f'  <link name="{name}">'] + _inertial(TINY_MASS, TINY_INERTIA, TINY_INERTIA, TINY_INERTIA)
            + (visual or []) + ["  </link>"])


def build_urdf(af, flight: bool = False) -> str:
    """The URDF; ``flight=True`` leaves out the gimbal and camera links (m100_flight.urdf: the
    simulator's physics body, one rigid body, about 2.5x faster to step; the gimbal is modelled
    kinematically by scmp_sim.sim.gimbal and drawn in the render clients)."""
    b, g = af.body, af.gimbal
    sx, sy, sz = b.centre_size_m
    d = b.arm_length_m / math.sqrt(2.0)
    hull_xy = 2 * (d + MOTOR_RADIUS)                      # the arms' footprint, motors included
    skid_z = -b.landing_gear_height_m + SKID_RADIUS
    out = ['<?xml version="1.0"?>',
           "<!-- GENERATED by assets/m100/build_m100.py from assets/m100/params.toml: do not edit by hand.",
           "     DJI Matrice 100 with a Zenmuse Z3 gimbal camera. Body frame FLU (x forward, y left, z up),",
           "     origin = frame centre = centre of mass. base_link carries the whole airframe mass",
           "     (gimbal included); rotor_*, gimbal_* and camera_link are frames of 1 g.",
           "     Rotors (X layout): 0 front-right CCW, 1 rear-left CCW, 2 front-left CW, 3 rear-right CW",
           "     (spin seen from above). Gimbal: yaw about +z (positive pans left); pitch joint axis is -y so",
           "     that a positive angle tilts the optical axis UP (0 level, -pi/2 straight down).",
           "     camera_link: +x = optical axis, origin at the lens front. -->",
           '<robot name="dji_m100">']

    out += ['  <link name="base_link">']
    out += _inertial(b.mass_kg, b.ixx_kg_m2, b.iyy_kg_m2, b.izz_kg_m2)
    out += _mesh_visual("body", "body") + _mesh_visual("arms", "arms") + _mesh_visual("gear", "gear")
    # One box per skid end rather than one long box per skid: Bullet's box-plane contact starts
    # with a single corner point, so a long skid box landing flat is struck at one end only and the
    # impact tips the aircraft over; a short box at each end lands on all four feet at once.
    out += ["    <!-- collision: the centre frame + arms hull, and a short box under each end of the two skids",
            "         (bottom at -landing_gear_height); the support footprint is the skids' -->"]
    out += _box_collision((max(sx, hull_xy), max(sy, hull_xy), sz), (0.0, 0.0, 0.0))
    for side in (+1, -1):
        for end in (+1, -1):
            out += _box_collision((FOOT_LENGTH, 2 * SKID_RADIUS, 2 * SKID_RADIUS),
                                  (end * (SKID_LENGTH - FOOT_LENGTH) / 2, side * SKID_Y, skid_z))
    out += ["  </link>"]

    for i, ((sxn, syn, spin, where), pos) in enumerate(zip(ROTORS, rotor_positions(af))):
        colour = "prop_front" if sxn > 0 else "prop_rear"
        out += [f"  <!-- rotor {i}: {where}, spins {spin} seen from above -->"]
        out += _tiny_link(f"rotor_{i}", _mesh_visual("propeller", colour))
        out += [f'  <joint name="rotor_{i}_joint" type="fixed">',
                '    <parent link="base_link"/>',
                f'    <child link="rotor_{i}"/>',
                f'    <origin xyz="{_v(pos)}" rpy="0 0 0"/>',
                "  </joint>"]

    if flight:
        out += ["  <!-- flight body: no gimbal links (see build_m100.build_urdf) -->", "</robot>"]
        return "\n".join(out) + "\n"
    rate = math.radians(g.max_rate_deg_s)
    out += ["  <!-- gimbal: yaw about +z at the mount; positive = pan left (CCW seen from above) -->"]
    out += _tiny_link("gimbal_yaw", _mesh_visual("gimbal_yoke", "yoke"))
    out += ['  <joint name="gimbal_yaw_joint" type="revolute">',
            '    <parent link="base_link"/>',
            '    <child link="gimbal_yaw"/>',
            f'    <origin xyz="{_v(g.mount_offset_m)}" rpy="0 0 0"/>',
            '    <axis xyz="0 0 1"/>',
            _limit(g.yaw_min_deg, g.yaw_max_deg, rate),
            "  </joint>"]
    out += ["  <!-- gimbal pitch: axis -y, so positive = optical axis UP, negative = down (-pi/2 straight down) -->"]
    out += _tiny_link("gimbal_pitch", _mesh_visual("camera", "camera"))
    out += ['  <joint name="gimbal_pitch_joint" type="revolute">',
            '    <parent link="gimbal_yaw"/>',
            '    <child link="gimbal_pitch"/>',
            '    <origin xyz="0 0 0" rpy="0 0 0"/>',
            '    <axis xyz="0 -1 0"/>',
            _limit(g.pitch_min_deg, g.pitch_max_deg, rate),
            "  </joint>"]
    out += ["  <!-- camera: +x = optical axis, +y left, +z up; origin at the lens front -->"]
    out += _tiny_link("camera_link")
    out += ['  <joint name="camera_joint" type="fixed">',
            '    <parent link="gimbal_pitch"/>',
            '    <child link="camera_link"/>',
            f'    <origin xyz="{_v((CAMERA_BOX[0] / 2 + LENS_LENGTH, 0.0, 0.0))}" rpy="0 0 0"/>',
            "  </joint>"]
    out += ["</robot>"]
    return "\n".join(out) + "\n"


def build(out_dir: Path, params: Path | None = None) -> list[Path]:
    """Write the URDFs and meshes of ``params`` (default assets/m100/params.toml) into
    ``out_dir``; the file is read and checked first (a one-line WorldDataError), so a bad one
    writes nothing."""
    af = load_airframe(params) if params else load_airframe()
    out_dir = Path(out_dir)
    (out_dir / MESH_DIR).mkdir(parents=True, exist_ok=True)
    written = []
    for name, mesh in sorted(build_meshes(af).items()):
        p = out_dir / MESH_DIR / f"{name}.obj"
        p.write_text(obj_text(name, mesh), newline="\n")
        written.append(p)
    p = out_dir / URDF_NAME
    p.write_text(build_urdf(af), newline="\n")
    written.append(p)
    p = out_dir / FLIGHT_URDF_NAME
    p.write_text(build_urdf(af, flight=True), newline="\n")
    written.append(p)
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE, help="output folder (default: assets/m100)")
    ap.add_argument("--params", type=Path, default=None, help="parameter file (default: assets/m100/params.toml)")
    args = ap.parse_args(argv)
    try:
        written = build(args.out, args.params)
    except USER_ERRORS as e:   # a bad params.toml: one line naming the value and the rule, nothing written
        print(f"{ap.prog}: error: {e}", file=sys.stderr)
        return 2
    for p in written:
        print(f"{p}  {p.stat().st_size} B")
    return 0


if __name__ == "__main__":
    sys.exit(main())
