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
from ..vehicle.camera_modes import CAMERA_MODES, PRIVACY, read_params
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
                       "camera_modes": CAMERA_MODES, "privacy": PRIVACY})


def load_airframe(path: str | Path = PARAMS_FILE) -> Airframe:
    """Parse params.toml (read once per path by :func:`~scmp_sim.vehicle.camera_modes.read_params`);
    an unreadable file, or a missing, unknown or malformed table or field, is a one-line WorldDataError."""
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
    if a.body.mass_kg <= 0 or a.rotor.thrust_coefficient <= 0 or a.thrust_to_weight <= 1.0:
        raise WorldDataError(f"{p}: the airframe cannot hover (mass, thrust coefficient or max rotor speed)")
    return a
