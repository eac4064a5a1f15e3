"""The airframe parameters of assets/m100/params.toml as typed dataclasses (SI units).

Every number lives in that file with its source; nothing here hard-codes one. Derived values
(hover rotor speed, thrust-to-weight) are properties so they always follow the file.

The file is checked against :data:`PARAMS_SCHEMA` (:mod:`scmp_sim.schema`), built from the
dataclasses' fields plus ``[camera_modes]`` (:data:`scmp_sim.vehicle.camera_modes.CAMERA_MODES`):
an unknown table or key, or a value of the wrong type, is a one-line error naming the file, the
table, the key and the nearest known one. The file is read by
:func:`scmp_sim.vehicle.camera_modes.read_params` (the one reader of params.toml, through
:func:`scmp_sim.schema.read_toml`, once per path), so a file that cannot be read or is not TOML is
that function's one line.

Imports: :mod:`scmp_sim.resources`, :mod:`scmp_sim.schema`, :mod:`scmp_sim.vehicle.camera_modes`,
:mod:`scmp_sim.world.city` (WorldDataError).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from dataclasses import fields as dc_fields
from pathlib import Path

from ..resources import M100_DIR, M100_PARAMS
from ..schema import INTEGER, NUMBER, STRING, Table, Value, array_of, check
from ..vehicle.camera_modes import (CAMERA_MODES, PRIVACY, SENSING, CameraModeError, broken_rule, load_camera_modes,
                                    read_params)
from ..vehicle.acoustics import NOISE, NoiseParamError, load_noise
from ..world.city import WorldDataError

ASSETS = M100_DIR
PARAMS_FILE = M100_PARAMS
GRAVITY = 9.81


@dataclass(frozen=True)
class Body:
    mass_kg: float
    max_takeoff_mass_kg: float
    wheelbase_m: float
    arm_length_m: float
    ixx_kg_m2: float
    iyy_kg_m2: float
    izz_kg_m2: float
    centre_size_m: tuple[float, float, float]
    landing_gear_height_m: float
    rotor_height_m: float


@dataclass(frozen=True)
class Rotor:
    count: int
    layout: str
    propeller: str
    propeller_diameter_m: float
    motor: str
    thrust_coefficient: float
    moment_constant_m: float
    max_speed_rad_s: float
    min_speed_rad_s: float
    time_constant_up_s: float
    time_constant_down_s: float


@dataclass(frozen=True)
class Aero:
    linear_drag_n_per_m_s: tuple[float, float, float]
    max_speed_m_s: float
    max_ascent_m_s: float
    max_descent_m_s: float


@dataclass(frozen=True)
class ControllerLimits:
    max_tilt_deg: float
    max_yaw_rate_deg_s: float
    physics_hz: int


@dataclass(frozen=True)
class Gimbal:
    model: str
    mass_kg: float
    pitch_min_deg: float
    pitch_max_deg: float
    yaw_min_deg: float
    yaw_max_deg: float
    max_rate_deg_s: float
    mount_offset_m: tuple[float, float, float]


@dataclass(frozen=True)
class Camera:
    hfov_wide_deg: float
    hfov_tele_deg: float
    resolutions: tuple[tuple[int, int], ...]
    sim_resolution: tuple[int, int]
    sensor_width_mm: float
    focal_wide_mm: float
    focal_tele_mm: float
    near_m: float
    far_m: float


@dataclass(frozen=True)
class Airframe:
    body: Body
    rotor: Rotor
    aero: Aero
    controller: ControllerLimits
    gimbal: Gimbal
    camera: Camera
    source: str = str(PARAMS_FILE)

    @property
    def weight_n(self) -> float:
        return self.body.mass_kg * GRAVITY

    @property
    def hover_rotor_speed_rad_s(self) -> float:
        """sqrt(m g / (n kf)): each rotor carries an n-th of the weight in hover."""
        return math.sqrt(self.weight_n / (self.rotor.count * self.rotor.thrust_coefficient))

    @property
    def thrust_to_weight(self) -> float:
        return self.rotor.count * self.rotor.thrust_coefficient * self.rotor.max_speed_rad_s ** 2 / self.weight_n


def _tuple(v):
    return tuple(_tuple(x) for x in v) if isinstance(v, list) else v


#: The TOML type of each field annotation used by the dataclasses above.
_TOML_TYPES: dict[str, Value] = {
    "float": NUMBER, "int": INTEGER, "str": STRING,
    "tuple[int, int]": array_of(INTEGER, length=2),
    "tuple[float, float, float]": array_of(NUMBER, length=3),
    "tuple[tuple[int, int], ...]": array_of(array_of(INTEGER, length=2), "an array of [width, height] pairs"),
}
_TABLES = (("body", Body), ("rotor", Rotor), ("aero", Aero), ("controller", ControllerLimits),
           ("gimbal", Gimbal), ("camera", Camera))
#: The whole of params.toml: one table per dataclass (its fields, typed), and [camera_modes].
PARAMS_SCHEMA = Table({**{name: Table({f.name: _TOML_TYPES[str(f.type)] for f in dc_fields(cls)})
                          for name, cls in _TABLES},
                       "camera_modes": CAMERA_MODES, "privacy": PRIVACY, "noise": NOISE,
                       "sensing": SENSING})


def load_airframe(path: str | Path = PARAMS_FILE) -> Airframe:
    """Parse params.toml (read once per path by :func:`~scmp_sim.vehicle.camera_modes.read_params`);
    an unreadable file, a missing, unknown or malformed table or field, or a physically impossible
    value (:func:`physical_problem`; a camera mode the gimbal or lens cannot take) is a one-line
    WorldDataError naming the file, the value and the rule."""
    p = Path(path)
    doc = read_params(p, WorldDataError)
    check(doc, PARAMS_SCHEMA, file=str(p), error=WorldDataError)
    parts = {}
    for name, cls in _TABLES:
        t = doc.get(name)
        if not isinstance(t, dict):
            raise WorldDataError(f"{p}: missing [{name}] table")
        fields = cls.__dataclass_fields__
        missing = [f for f in fields if f not in t]
        if missing:
            raise WorldDataError(f"{p}: [{name}] lacks {missing[0]}")
        try:
            parts[name] = cls(**{f: _tuple(t[f]) for f in fields})
        except TypeError as e:
            raise WorldDataError(f"{p}: [{name}]: {e}") from None
        for f in fields:
            v = getattr(parts[name], f)
            if isinstance(v, float) and not math.isfinite(v):
                raise WorldDataError(f"{p}: [{name}] {f} must be finite")
    a = Airframe(source=str(p), **parts)
    problem = physical_problem(a)
    if problem is not None:
        raise WorldDataError(f"{p}: {problem}")
    try:   # the camera modes within the gimbal's and the lens's reach (checked where the modes are read)
        load_camera_modes(p)
    except CameraModeError as e:
        raise WorldDataError(str(e)) from None
    try:   # the [noise] values against their rules (scmp_sim.vehicle.acoustics.noise_problem)
        load_noise(p)
    except NoiseParamError as e:
        raise WorldDataError(str(e)) from None
    return a


def physical_problem(a: Airframe) -> str | None:
    """The first physical impossibility of airframe ``a`` as one line naming the value and the
    rule (``[body] mass_kg = -1 breaks the rule: must be > 0 kg``), or None. The rules: masses,
    lengths, inertias, rotor constants, speeds, rates and clip planes positive where a zero or
    negative value has no physical meaning; a rigid body's principal moments (each at most the
    sum of the other two); the X quad the mixer flies (4 rotors, the wheelbase twice the arm,
    propellers that do not overlap); maximum thrust above the weight (else it cannot hover);
    ordered ranges (min below max: rotor speeds, gimbal angles, zoom, clip planes)."""
    b, r, ae, c, g, cam = a.body, a.rotor, a.aero, a.controller, a.gimbal, a.camera
    positive = (("body", b, ("mass_kg", "kg"), ("wheelbase_m", "m"), ("arm_length_m", "m"), ("ixx_kg_m2", "kg m2"),
                 ("iyy_kg_m2", "kg m2"), ("izz_kg_m2", "kg m2"), ("landing_gear_height_m", "m")),
                ("rotor", r, ("propeller_diameter_m", "m"), ("thrust_coefficient", "N/(rad/s)^2"),
                 ("moment_constant_m", "m"), ("max_speed_rad_s", "rad/s"), ("time_constant_up_s", "s"),
                 ("time_constant_down_s", "s")),
                ("aero", ae, ("max_speed_m_s", "m/s"), ("max_ascent_m_s", "m/s"), ("max_descent_m_s", "m/s")),
                ("controller", c, ("max_yaw_rate_deg_s", "deg/s"), ("physics_hz", "Hz")),
                ("gimbal", g, ("max_rate_deg_s", "deg/s")),
                ("camera", cam, ("hfov_wide_deg", "deg"), ("hfov_tele_deg", "deg"), ("sensor_width_mm", "mm"),
                 ("focal_wide_mm", "mm"), ("focal_tele_mm", "mm"), ("near_m", "m")))
    for table, obj, *keys in positive:
        for key, unit in keys:
            if not getattr(obj, key) > 0:
                return broken_rule(table, key, getattr(obj, key), f"must be > 0 {unit}")
    if b.max_takeoff_mass_kg < b.mass_kg:
        return broken_rule("body", "max_takeoff_mass_kg", b.max_takeoff_mass_kg,
                           f"must be >= [body] mass_kg ({b.mass_kg:g} kg)")
    if min(b.centre_size_m) <= 0:
        return broken_rule("body", "centre_size_m", b.centre_size_m, "every side must be > 0 m")
    moments = {"ixx_kg_m2": b.ixx_kg_m2, "iyy_kg_m2": b.iyy_kg_m2, "izz_kg_m2": b.izz_kg_m2}
    for key, v in moments.items():
        rest = [k for k in moments if k != key]
        both = moments[rest[0]] + moments[rest[1]]
        if v > both:
            return broken_rule("body", key, v, f"a principal moment of inertia is at most the sum of the other two "
                                               f"({rest[0]} + {rest[1]} = {both:g} kg m2)")
    if r.count != 4 or r.layout.upper() != "X":
        return broken_rule("rotor", "count" if r.count != 4 else "layout", r.count if r.count != 4 else r.layout,
                           'the flight controller mixes an X quad: count = 4, layout = "X"')
    if abs(b.arm_length_m - b.wheelbase_m / 2) > 0.01 * b.wheelbase_m:
        return broken_rule("body", "arm_length_m", b.arm_length_m, f"an X quad's arm is half its diagonal wheelbase "
                                                                  f"([body] wheelbase_m / 2 = {b.wheelbase_m / 2:g} m)")
    spacing = b.arm_length_m * math.sqrt(2.0)
    if r.propeller_diameter_m >= spacing:
        return broken_rule("rotor", "propeller_diameter_m", r.propeller_diameter_m,
                           "neighbouring propellers must not overlap: less than the rotor spacing arm_length_m x "
                           f"sqrt(2) = {spacing:.3f} m")
    if not 0 <= r.min_speed_rad_s < r.max_speed_rad_s:
        return broken_rule("rotor", "min_speed_rad_s", r.min_speed_rad_s,
                           f"must be >= 0 and below max_speed_rad_s ({r.max_speed_rad_s:g} rad/s)")
    thrust = r.count * r.thrust_coefficient * r.max_speed_rad_s ** 2
    if thrust <= a.weight_n:
        return (f"the airframe cannot hover: the maximum thrust count x thrust_coefficient x max_speed_rad_s^2 = "
                f"{r.count} x {r.thrust_coefficient:g} x {r.max_speed_rad_s:g}^2 = {thrust:.1f} N must exceed the "
                f"weight [body] mass_kg x g = {b.mass_kg:g} x {GRAVITY:g} = {a.weight_n:.1f} N "
                "(raise [rotor] max_speed_rad_s or thrust_coefficient, or lower the mass)")
    if min(ae.linear_drag_n_per_m_s) < 0:
        return broken_rule("aero", "linear_drag_n_per_m_s", ae.linear_drag_n_per_m_s, "drag must be >= 0 N/(m/s)")
    if not 0 < c.max_tilt_deg < 90:
        return broken_rule("controller", "max_tilt_deg", c.max_tilt_deg, "must be in (0, 90) deg (at 90 the thrust "
                                                                         "has nothing left to hold the height)")
    if g.mass_kg < 0:
        return broken_rule("gimbal", "mass_kg", g.mass_kg, "must be >= 0 kg")
    for lo, hi, bound in (("pitch_min_deg", "pitch_max_deg", 180.0), ("yaw_min_deg", "yaw_max_deg", 360.0)):
        vlo, vhi = getattr(g, lo), getattr(g, hi)
        if not -bound <= vlo < vhi <= bound:
            return broken_rule("gimbal", lo, vlo, f"must be below {hi} ({vhi:g} deg), both within +-{bound:g} deg")
    if cam.hfov_tele_deg > cam.hfov_wide_deg or cam.hfov_wide_deg >= 180:
        return broken_rule("camera", "hfov_tele_deg", cam.hfov_tele_deg,
                           f"0 < hfov_tele_deg <= hfov_wide_deg ({cam.hfov_wide_deg:g}) < 180 deg")
    if cam.focal_tele_mm < cam.focal_wide_mm:
        return broken_rule("camera", "focal_tele_mm", cam.focal_tele_mm,
                           f"must be >= focal_wide_mm ({cam.focal_wide_mm:g} mm): the zoom's long end")
    if cam.far_m <= cam.near_m:
        return broken_rule("camera", "far_m", cam.far_m, f"must exceed near_m ({cam.near_m:g} m)")
    for key, res in (("resolutions", cam.resolutions), ("sim_resolution", (cam.sim_resolution,))):
        if any(min(wh) < 1 for wh in res):
            return broken_rule("camera", key, cam.resolutions if key == "resolutions" else cam.sim_resolution,
                               "every [width, height] must be >= 1 px")
    return None
