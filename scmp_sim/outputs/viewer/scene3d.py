"""What the 3D views draw, built from the run's events (shared by the live meshcat view and the
static HTML recorder).

Everything here is made from the events alone (``RunStarted``'s buildings, regions, grid and
reference; ``PlanChanged``; ``StepArrived``; ``MapUpdate``; ``PoseSample``), never from a
simulator object, so a run flown over MAVLink is drawn the same way.

Colours follow the paper's Fig. 2 ("the black line is the reference path generated off-line;
the blue one is generated at the first phase in Alg. 1 ... the second phase tweaks these parts
by adjusting both trajectory and camera configuration, i.e., the green parts"): residential
buildings in red shades, commercial / obstacle ones in blue shades, darker the taller
(:func:`scmp_sim.world.mesh.building_colour`, the colours the simulator's camera sees);
reference path black, phase-1 detours blue, phase-2 segments (and every cell flown with the
camera reconfigured) green, EXACT's full re-solves purple. Paths are drawn as square tubes
(WebGL ignores line widths: a 1-pixel line vanishes over a city 1 km across).

Units: ENU metres, the world's local frame; meshcat's frame is the same (z up).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import meshcat.geometry as g
import numpy as np
import shapely
import trimesh
from meshcat import transformations as tf
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from scmp_sim.resources import M100_DIR
from scmp_sim.sim.airframe import load_airframe
from scmp_sim.world.city import BuildingClass
from scmp_sim.world.mesh import building_colour

#: RGB 0..255 of each path label (Fig. 2 plus EXACT's full re-solve).
PATH_COLOURS: dict[str, tuple[int, int, int]] = {
    "reference": (0, 0, 0),
    "phase1": (0, 0, 255),
    "phase2": (0, 200, 0),
    "full": (150, 0, 200),
}
#: Which label a PlanChanged phase gives the edges it changed ('sc' only changes the camera).
PHASE_LABEL = {"reference": "reference", "phase1": "phase1", "phase2": "phase2", "full": "full", "sc": "phase2"}
#: Colours of the risk spheres: r_low (denied), r_high (risk ignored beyond), regions not yet known.
SPHERE_LOW = 0xC00000
SPHERE_HIGH = 0xFF8C00
SPHERE_UNKNOWN = 0x9090A0
FRUSTUM_COLOUR = 0xFFD700
UAV_MARK_COLOUR = 0xFFD700
GROUND_COLOUR = 0xD8DCD0
BACKGROUND_TOP = [250, 250, 250]
BACKGROUND_BOTTOM = [215, 222, 230]

#: The M100 is 0.65 m across: drawn this many cells wide so it shows over a city.
UAV_SIZE_CELLS = 0.9
M100_SPAN_M = 0.65


def hex_colour(rgb) -> int:
    r, g, b = (int(round(float(x))) for x in rgb[:3])
    return (r << 16) | (g << 8) | b


def _cls_enum(name: str):

    try:
        return BuildingClass(name)
    except ValueError:            # 'commercial', 'industrial', ...: obstacles, drawn blue
        return BuildingClass.OBSTACLE


def building_rgb(cls: str, height_m: float) -> np.ndarray:
    """RGB floats 0..1 of a building (the simulator's colours; 'ignored' drawn light grey)."""

    c = _cls_enum(cls)
    if c is BuildingClass.IGNORED:
        return np.array([0.8, 0.8, 0.8])
    return building_colour(c, height_m)[:3] / 255.0


# --- geometry -----------------------------------------------------------------------------------

def buildings_mesh(buildings) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Merged (vertices (n, 3), faces (m, 3), vertex colours (n, 3) in 0..1) of every building
    (``events.BuildingInfo``: footprint extruded from base to base + height), or None."""

    vs, fs, cs, off = [], [], [], 0
    for b in buildings:
        fp = np.asarray(b.footprint, dtype=float).reshape(-1, 2)
        if len(fp) < 3 or not (b.height_m > 0):
            continue
        poly = Polygon(fp)
        if not poly.is_valid:
            poly = shapely.make_valid(poly)
        parts = [p for p in shapely.get_parts(poly) if isinstance(p, Polygon) and p.area > 1e-6]
        for part in parts:
            try:
                m = trimesh.creation.extrude_polygon(orient(part, 1.0), float(b.height_m), engine="earcut")
            except Exception:   # noqa: BLE001 - a degenerate footprint is left out of the picture
                continue
            v = np.asarray(m.vertices, dtype=float)
            v[:, 2] += float(b.base_m)
            vs.append(v)
            fs.append(np.asarray(m.faces, dtype=np.int64) + off)
            cs.append(np.tile(building_rgb(b.cls, b.height_m), (len(v), 1)))
            off += len(v)
    if not vs:
        return None
    return np.vstack(vs), np.vstack(fs), np.vstack(cs)


def spheres_mesh(centres, radii, subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray] | None:
    """Merged icospheres (vertices, faces) at ``centres`` (n, 3) m with ``radii`` (n,) m."""

    centres = np.asarray(centres, dtype=float).reshape(-1, 3)
    radii = np.asarray(radii, dtype=float).reshape(-1)
    keep = radii > 0
    if not keep.any():
        return None
    unit = trimesh.creation.icosphere(subdivisions=subdivisions)
    uv, uf = np.asarray(unit.vertices), np.asarray(unit.faces)
    c, r = centres[keep], radii[keep]
    v = (uv[None, :, :] * r[:, None, None] + c[:, None, :]).reshape(-1, 3)
    f = (uf[None, :, :] + (np.arange(len(c)) * len(uv))[:, None, None]).reshape(-1, 3)
    return v, f


_BOX_FACES = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                       [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]])


def tubes_mesh(segments, width_m: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Square tubes (vertices, faces) of side ``width_m`` along segments [(p0, p1), ...] (m),
    each extended by half a width at both ends so consecutive segments join without a gap."""
    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 3)
    if len(seg) == 0:
        return None
    d = seg[:, 1] - seg[:, 0]
    ln = np.linalg.norm(d, axis=1)
    seg, d, ln = seg[ln > 1e-9], d[ln > 1e-9], ln[ln > 1e-9]
    if len(seg) == 0:
        return None
    u = d / ln[:, None]
    ref = np.where(np.abs(u[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    a = np.cross(u, ref)
    a /= np.linalg.norm(a, axis=1)[:, None]
    b = np.cross(u, a)
    h = width_m / 2
    p0 = seg[:, 0] - u * h
    p1 = seg[:, 1] + u * h
    corners = np.stack([(a + b), (-a + b), (-a - b), (a - b)], axis=1) * h       # (n, 4, 3)
    v = np.concatenate([p0[:, None] + corners, p1[:, None] + corners], axis=1)    # (n, 8, 3)
    f = _BOX_FACES[None] + (np.arange(len(seg)) * 8)[:, None, None]
    return v.reshape(-1, 3), f.reshape(-1, 3)


def frustum_mesh(hfov_deg: float, aspect: float, length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A pyramid (vertices, faces) from the camera centre along +x (the gimbal's optical axis
    in FLU at zero angles), ``length_m`` deep, ``hfov_deg`` wide, width / height = ``aspect``."""
    hw = length_m * math.tan(math.radians(hfov_deg) / 2)
    hh = hw / max(aspect, 1e-6)
    v = np.array([[0, 0, 0], [length_m, hw, hh], [length_m, -hw, hh], [length_m, -hw, -hh], [length_m, hw, -hh]],
                 dtype=float)
    f = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [1, 3, 2], [1, 4, 3]])
    return v, f


def frustum_edges(hfov_deg: float, aspect: float, length_m: float) -> np.ndarray:
    """(3, 16) line-segment points (meshcat's LineSegments layout) of the frustum's 8 edges."""
    v, _ = frustum_mesh(hfov_deg, aspect, length_m)
    pairs = [(0, 1), (0, 2), (0, 3), (0, 4), (1, 2), (2, 3), (3, 4), (4, 1)]
    return np.array([v[i] for p in pairs for i in p], dtype=np.float32).T


# --- the M100 -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ModelPart:
    """One visual of the airframe: OBJ text (or None: a box of ``box_size``), RGBA, the link
    pose in the body frame (4x4) and whether it turns with the gimbal (yaw and pitch)."""

    name: str
    obj_text: str | None
    rgba: tuple[float, float, float, float]
    pose: np.ndarray
    on_gimbal: bool
    box_size: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _origin(el) -> np.ndarray:

    m = np.eye(4)
    o = el.find("origin") if el is not None else None
    if o is None:
        return m
    xyz = [float(x) for x in o.get("xyz", "0 0 0").split()]
    rpy = [float(x) for x in o.get("rpy", "0 0 0").split()]
    m = tf.euler_matrix(rpy[0], rpy[1], rpy[2], "sxyz")
    m[:3, 3] = xyz
    return m


def m100_parts(folder: Path = M100_DIR) -> list[ModelPart]:
    """The M100's visuals from assets/m100/m100.urdf and meshes/*.obj (made by build_m100.py),
    posed with every joint at zero; the gimbal links (below ``gimbal_yaw_joint``) are marked
    ``on_gimbal`` and posed relative to the gimbal centre. Without the files: a box airframe."""
    urdf = folder / "m100.urdf"
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError):
        return [ModelPart("body", None, (0.2, 0.2, 0.22, 1.0), np.eye(4), False, (0.28, 0.28, 0.09)),
                ModelPart("arms", None, (0.1, 0.1, 0.1, 1.0), np.eye(4), False, (0.65, 0.03, 0.03)),
                ModelPart("camera", None, (0.1, 0.1, 0.1, 1.0), np.eye(4), True, (0.07, 0.065, 0.06))]
    joints = {}
    for j in root.findall("joint"):
        joints[j.find("child").get("link")] = (j.find("parent").get("link"), _origin(j), j.get("name"))
    gimbal_links = set()
    for child, (_, _, name) in joints.items():
        if name == "gimbal_yaw_joint":
            gimbal_links.add(child)
    changed = True
    while changed:
        changed = False
        for child, (parent, _, _) in joints.items():
            if parent in gimbal_links and child not in gimbal_links:
                gimbal_links.add(child)
                changed = True

    def pose_of(link: str, stop_at_gimbal: bool) -> np.ndarray:
        m = np.eye(4)
        while link in joints:
            parent, o, name = joints[link]
            if stop_at_gimbal and name == "gimbal_yaw_joint":
                return m           # relative to the gimbal centre
            m = o @ m
            link = parent
        return m

    parts = []
    for link in root.findall("link"):
        lname = link.get("name")
        for k, vis in enumerate(link.findall("visual")):
            mesh = vis.find("geometry/mesh")
            if mesh is None:
                continue
            try:
                text = (folder / mesh.get("filename")).read_text()
            except OSError:
                continue
            col = vis.find("material/color")
            rgba = tuple(float(x) for x in (col.get("rgba") if col is not None else "0.3 0.3 0.3 1").split())
            on_g = lname in gimbal_links
            parts.append(ModelPart(f"{lname}_{k}", text, rgba, pose_of(lname, on_g) @ _origin(vis), on_g))
    return parts


def gimbal_mount(folder: Path = M100_DIR) -> np.ndarray:
    """The gimbal centre in the body frame (m): params.toml's [gimbal] mount_offset_m."""
    try:

        return np.asarray(load_airframe().gimbal.mount_offset_m, dtype=float).reshape(3)
    except Exception:   # noqa: BLE001 - cosmetic
        return np.array([0.10, 0.0, -0.10])


def gimbal_matrix(pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Rotation (3x3) of the gimbal head in the body frame: yaw about z (left positive), then
    pitch, positive looking up (the simulator's convention, scmp_sim.sim.gimbal); the head's +x
    is the optical axis."""
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    cp, sp = math.cos(-pitch_rad), math.sin(-pitch_rad)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return rz @ ry


def quat_matrix(q) -> np.ndarray:
    """Rotation (3x3) of a quaternion (x, y, z, w); identity for a zero / non-finite one."""
    x, y, z, w = (float(v) for v in np.asarray(q, dtype=float).reshape(4))
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (n > 0 and math.isfinite(n)):
        return np.eye(3)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def transform(rotation=None, translation=None, scale: float = 1.0) -> np.ndarray:
    m = np.eye(4)
    if rotation is not None:
        m[:3, :3] = np.asarray(rotation, dtype=float)
    if scale != 1.0:
        m[:3, :3] = m[:3, :3] * scale
    if translation is not None:
        m[:3, 3] = np.asarray(translation, dtype=float).reshape(3)
    return m


# --- the plan as drawn ----------------------------------------------------------------------------

Cell = tuple[int, int, int]


@dataclass
class PlanTracker:
    """The trajectory as Fig. 2 draws it: the edges flown so far plus the current plan to the
    goal, each edge labelled by what produced it ('reference', 'phase1', 'phase2', 'full').

    An edge keeps its label while later plans keep it; an edge a plan adds gets that plan's
    phase (:data:`PHASE_LABEL`); an edge into a cell the plan flies with the camera
    reconfigured (mode != 0) is 'phase2' (green), whoever planned it. ``version`` counts the
    changes (for redrawing)."""

    reference: list[Cell] = field(default_factory=list)
    flown: list[Cell] = field(default_factory=list)
    plan: list[Cell] = field(default_factory=list)
    labels: dict[tuple[Cell, Cell], str] = field(default_factory=dict)
    camera_cells: set = field(default_factory=set)
    version: int = 0

    @staticmethod
    def _cells(a) -> list[Cell]:
        return [tuple(int(v) for v in c) for c in np.asarray(a, dtype=np.int64).reshape(-1, 3)]

    def start(self, reference) -> None:
        self.reference = self._cells(reference)
        self.plan = list(self.reference)
        self.flown = self.reference[:1]
        self.labels = {(a, b): "reference" for a, b in zip(self.reference, self.reference[1:])}
        self.version += 1

    def change(self, phase: str, cells, modes) -> None:
        cells = self._cells(cells)
        if not cells:
            return
        modes = np.asarray(modes, dtype=np.int64).reshape(-1)
        label = PHASE_LABEL.get(phase, "full")
        for k, (a, b) in enumerate(zip(cells, cells[1:])):
            cam = k + 1 < len(modes) and modes[k + 1] != 0
            if cam:
                self.labels[(a, b)] = "phase2"
                self.camera_cells.add(b)
            elif (a, b) not in self.labels:
                self.labels[(a, b)] = label
        if self.flown and cells[0] != self.flown[-1]:
            self.flown.append(cells[0])
        self.plan = cells
        self.version += 1

    def arrive(self, cell) -> None:
        c = tuple(int(v) for v in cell)
        if not self.flown or self.flown[-1] != c:
            self.flown.append(c)
            if self.plan and c in self.plan:          # drop the flown part of the plan
                self.plan = self.plan[self.plan.index(c):]
            self.version += 1

    def edges(self) -> list[tuple[Cell, Cell, str]]:
        """(a, b, label) of the flown edges then the remaining plan's, duplicates dropped."""
        out, seen = [], set()
        for path in (self.flown, self.plan):
            for a, b in zip(path, path[1:]):
                if a == b or (a, b) in seen:
                    continue
                seen.add((a, b))
                out.append((a, b, self.labels.get((a, b), "full")))
        return out


@dataclass(frozen=True)
class GridFrame:
    """Cell -> ENU metres of a run (from RunStarted)."""

    shape: tuple[int, int, int]
    cell_size: float
    origin: np.ndarray

    @staticmethod
    def of(run_started) -> "GridFrame":
        o = np.zeros(3)
        g = np.asarray(run_started.grid_origin, dtype=float).reshape(-1)
        o[:len(g[:3])] = g[:3]
        return GridFrame(tuple(int(x) for x in run_started.grid_shape), float(run_started.cell_size_m), o)

    def centre(self, cell) -> np.ndarray:
        return self.origin + (np.asarray(cell, dtype=float) + 0.5) * self.cell_size

    def extent(self) -> tuple[np.ndarray, np.ndarray]:
        lo = self.origin.copy()
        hi = self.origin + np.asarray(self.shape, dtype=float) * self.cell_size
        return lo, hi


def segments_by_label(tracker: PlanTracker, frame: GridFrame, skip_reference: bool = True) -> dict[str, np.ndarray]:
    """label -> (n, 2, 3) ENU segments of the tracker's trajectory (reference-labelled edges
    left out with ``skip_reference``: the reference tube already draws them)."""
    out: dict[str, list] = {}
    for a, b, lab in tracker.edges():
        if skip_reference and lab == "reference":
            continue
        out.setdefault(lab, []).append((frame.centre(a), frame.centre(b)))
    return {k: np.asarray(v) for k, v in out.items()}


# --- meshcat objects --------------------------------------------------------------------------------

def mc_mesh(v, f, colour: int = 0x888888, opacity: float = 1.0, vertex_colours=None, basic: bool = False,
            wireframe: bool = False):
    """A meshcat Mesh object of (vertices, faces): Lambert-lit (or unlit with ``basic``, for
    exact colours), translucent when opacity < 1, vertex-coloured if colours are given."""

    geom = g.TriangularMeshGeometry(np.asarray(v, dtype=np.float32), np.asarray(f, dtype=np.uint32),
                                    color=None if vertex_colours is None else np.asarray(vertex_colours, np.float32))
    kw = dict(color=colour, opacity=opacity, transparent=opacity < 1.0, vertexColors=vertex_colours is not None,
              wireframe=wireframe)
    if opacity < 1.0:
        kw["depthWrite"] = False     # translucent shells must not hide what lies inside them
    mat = g.MeshBasicMaterial(**kw) if basic else g.MeshLambertMaterial(**kw)
    return g.Mesh(geom, mat)


def camera_view(frame: GridFrame) -> tuple[np.ndarray, np.ndarray]:
    """(target, offset) of the default view: the grid's centre, seen from the south-west and
    above at a distance that fits the whole grid (ENU m)."""
    lo, hi = frame.extent()
    target = (lo + hi) / 2
    target[2] = 0.25 * float(hi[2] - lo[2])
    span = float(max(hi[0] - lo[0], hi[1] - lo[1], 10.0))
    d = np.array([-0.3, -0.8, 0.75])
    offset = d / np.linalg.norm(d) * (0.95 * span + 1.2 * float(hi[2] - lo[2]))
    return target, offset


def setup_viewer(vis, frame: GridFrame, bounds: tuple[float, float, float, float] | None = None) -> None:
    """Background, ground, camera and clip planes for a city of the run's size. bounds: (x0, y0,
    x1, y1) ENU m the ground must cover besides the grid (the buildings' extent)."""

    vis["/Background"].set_property("visible", False)
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    target, offset = camera_view(frame)
    # meshcat's orbit controls always look at the scene origin: move the world so that the
    # grid's centre sits there (world/* keep ENU coordinates inside the 'world' node)
    vis["world"].set_transform(transform(translation=-target))
    # the camera sits in a frame rotated +90 deg about x (three.js y up): ENU (e, n, u) -> (e, u, -n)
    vis["/Cameras/default/rotated/<object>"].set_property("position", [float(offset[0]), float(offset[2]), float(-offset[1])])
    span = float(np.linalg.norm(offset))
    vis["/Cameras/default/rotated/<object>"].set_property("far", span * 20)
    vis["/Cameras/default/rotated/<object>"].set_property("near", max(0.1, span / 2000))
    lo, hi = frame.extent()
    lo, hi = lo[:2] - 0.3 * (hi - lo)[:2] - 25, hi[:2] + 0.3 * (hi - lo)[:2] + 25
    if bounds is not None:
        lo = np.minimum(lo, np.asarray(bounds[:2], dtype=float) - 10)
        hi = np.maximum(hi, np.asarray(bounds[2:], dtype=float) + 10)
    size = hi - lo
    centre = (lo + hi) / 2
    vis["world/ground"].set_object(g.Box([float(size[0]), float(size[1]), 0.2]),
                                   g.MeshLambertMaterial(color=GROUND_COLOUR))
    vis["world/ground"].set_transform(transform(translation=[centre[0], centre[1], -0.15]))
