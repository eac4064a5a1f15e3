"""The camera-mode table: what each planner camera mode means to the gimbal camera.

A planner camera mode is a name (``nominal``, ``reduced``, ``privacy``, ...; the world's
``[camera]`` table gives its sphere-model weight ws) and, in ``assets/m100/params.toml
[camera_modes]``, a physical camera configuration: gimbal pitch (deg, -90 straight down, +30 the
Z3's upper stop), gimbal yaw (deg, ENU: 0 east, 90 north; world-fixed, the Z3 pans independently of
the airframe, so what a cell exposes does not depend on the path), focal length (mm, the zoom) and
the recording resolution (px). The horizontal field of view follows from the focal length and the
sensor width (``[camera] sensor_width_mm``), the vertical one from the recording's aspect ratio.
This module is the one parser of that table (and :func:`read_params` the one reader of
params.toml, for the airframe too); the simulator, the MAVLink vehicle, the mission loop, the grid
replay and the camera risk model read it from here, and a vehicle looks a mode up by name with
:func:`camera_mode`. The table is checked against
:data:`CAMERA_MODES` (every mode needs ``pitch_deg``, ``focal_length_mm`` and ``resolution``;
``yaw_deg`` defaults to 0, ``ws`` to none; any other key is an error naming the nearest known one;
a non-positive focal length or resolution, or a pitch or focal length the file's own gimbal
(``[gimbal]`` pitch range) or lens (``[camera]`` zoom range) cannot take, is a one-line error).

Imports: the standard library, :mod:`scmp_sim.errors`, :mod:`scmp_sim.resources`,
:mod:`scmp_sim.schema`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from scmp_sim.errors import UserError
from scmp_sim.resources import M100_PARAMS
from scmp_sim.schema import INTEGER, NUMBER, STRING as STRING_V, Table, array_of, check, nearest, read_toml


class CameraModeError(UserError):
    """A camera mode that the table does not define, or a malformed table (one line)."""


#: params.toml documents read so far, by resolved path: the file is read once per process
#: (the airframe, the camera-mode table and the privacy constants all come from it).
_PARAMS_DOCS: dict[str, dict] = {}


def read_params(path: str | Path = M100_PARAMS, error: type[Exception] = CameraModeError) -> dict:
    """The TOML document of an airframe parameter file (default the M100's params.toml), read
    through :func:`scmp_sim.schema.read_toml` once per path and kept: the one reader of the file,
    for this table, ``[privacy]`` and :func:`scmp_sim.sim.airframe.load_airframe`. The document
    is shared, so callers only read it. A file that cannot be read or is not TOML raises
    ``error`` with one line naming ``path`` as given (nothing is kept then)."""
    key = str(Path(path).resolve())
    doc = _PARAMS_DOCS.get(key)
    if doc is None:
        doc = _PARAMS_DOCS[key] = read_toml(path, error)
    return doc


#: ``[camera_modes]``: any mode name -> its physical configuration.
CAMERA_MODES = Table(values=Table({"pitch_deg": NUMBER, "yaw_deg": NUMBER, "focal_length_mm": NUMBER,
                                   "resolution": array_of(INTEGER, "[width, height] pixels"), "ws": NUMBER},
                                  required=("pitch_deg", "focal_length_mm", "resolution")))

#: ``[privacy]``: the camera risk model's constants (DORI levels, weights, yard, r_low).
PRIVACY = Table({"dori_levels": array_of(STRING_V, "an array of level names"),
                 "dori_px_per_m": array_of(NUMBER, "an array of pixel densities (px/m)"),
                 "dori_weights": array_of(NUMBER, "an array of weights"),
                 "yard_m": NUMBER, "r_low_m": NUMBER, "presence": STRING_V})

#: IEC EN 62676-4 (DORI) levels and their pixel densities at the target (px/m).
DORI_LEVELS = ("detect", "observe", "recognise", "identify")
DORI_PX_PER_M = (25.0, 62.5, 125.0, 250.0)


@dataclass(frozen=True)
class PrivacyParams:
    """The camera risk model's constants (params.toml ``[privacy]``, a world's ``[risk]``).

    levels: DORI level names, coarsest first; px_per_m: their pixel densities at the target
    (px/m, strictly increasing); weights: each level's weight in a region's exposure (>= 0);
    yard_m: yard width around a footprint (m); r_low_m: presence is denied within this distance
    (m) of a region's centre cell; presence: the presence model, where else presence is denied
    (a name of ``scmp_sim.world.presence.PRESENCE_MODELS``, which checks it when a world's
    camera model is built: "centre", eq 1's distance only, or "yard", also near the private area)."""

    levels: tuple[str, ...] = DORI_LEVELS
    px_per_m: tuple[float, ...] = DORI_PX_PER_M
    weights: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4)
    yard_m: float = 10.0
    r_low_m: float = 5.0
    presence: str = "centre"

    def __post_init__(self) -> None:
        n = len(self.levels)
        if n == 0 or len(self.px_per_m) != n or len(self.weights) != n:
            raise CameraModeError(f"privacy: dori_levels, dori_px_per_m and dori_weights must have the same length "
                                  f"(> 0), got {n}, {len(self.px_per_m)}, {len(self.weights)}")
        if any(not (math.isfinite(x) and x > 0) for x in self.px_per_m):
            raise CameraModeError(f"privacy: dori_px_per_m must be > 0 px/m, got {list(self.px_per_m)}")
        if any(b <= a for a, b in zip(self.px_per_m, self.px_per_m[1:])):
            raise CameraModeError(f"privacy: dori_px_per_m must increase from {self.levels[0]} to "
                                  f"{self.levels[-1]}, got {list(self.px_per_m)}")
        if any(not (math.isfinite(w) and w >= 0) for w in self.weights):
            raise CameraModeError(f"privacy: dori_weights must be >= 0, got {list(self.weights)}")
        for k in ("yard_m", "r_low_m"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise CameraModeError(f"privacy: {k} must be >= 0 m, got {v:g}")

    def replace(self, table: dict, where: str) -> "PrivacyParams":
        """These constants with the keys of ``table`` (a ``[privacy]``-like table) overriding them."""
        kw = {}
        names = {"dori_levels": "levels", "dori_px_per_m": "px_per_m", "dori_weights": "weights",
                 "yard_m": "yard_m", "r_low_m": "r_low_m", "presence": "presence"}
        for k, attr in names.items():
            if k in table:
                v = table[k]
                kw[attr] = tuple(str(x) if attr == "levels" else float(x) for x in v) if isinstance(v, list) \
                    else (str(v) if attr == "presence" else float(v))
        try:
            return PrivacyParams(**{**self.__dict__, **kw})
        except CameraModeError as e:
            raise CameraModeError(f"{where}: {str(e).removeprefix('privacy: ')}") from None


def load_privacy(path: Path = M100_PARAMS) -> PrivacyParams:
    """``[privacy]`` of params.toml (defaults where it is absent); a bad table is one line."""
    return _load_privacy(str(Path(path).resolve()))


@lru_cache(maxsize=8)
def _load_privacy(path: str) -> PrivacyParams:
    table = read_params(path).get("privacy", {})
    check(table, PRIVACY, where="privacy", file=path, error=CameraModeError)
    return PrivacyParams().replace(table, f"{path}: [privacy]")


#: ``[sensing]``: the camera sensing model's constants (scmp_sim.world.camera_sensing).
SENSING = Table({"min_pixels": NUMBER, "min_surface_fraction": NUMBER, "detector_width_px": INTEGER})


@dataclass(frozen=True)
class SensingParams:
    """The camera sensing model's constants (params.toml ``[sensing]``): a region becomes
    detectable from a cell in a mode when at least ``min_surface_fraction`` (0..1) of its
    building's surface (roof and walls) is in the mode's frame and unoccluded, and the building is
    at least ``min_pixels`` px across in the detector's input, the mode's recorded frame scaled to
    ``detector_width_px`` px wide (the detector's input width). N and f_min are estimates until
    the detector's calibration measures them."""

    min_pixels: float = 10.0
    min_surface_fraction: float = 0.1
    detector_width_px: int = 416

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_pixels) and self.min_pixels > 0):
            raise CameraModeError(f"sensing: min_pixels must be > 0 px, got {self.min_pixels:g}")
        if not (math.isfinite(self.min_surface_fraction) and 0 < self.min_surface_fraction <= 1):
            raise CameraModeError(f"sensing: min_surface_fraction must be in (0, 1], got {self.min_surface_fraction:g}")
        if not self.detector_width_px >= 1:
            raise CameraModeError(f"sensing: detector_width_px must be >= 1 px, got {self.detector_width_px}")


def load_sensing(path: Path = M100_PARAMS) -> SensingParams:
    """``[sensing]`` of params.toml (defaults where it is absent); a bad table is one line."""
    return _load_sensing(str(Path(path).resolve()))


@lru_cache(maxsize=8)
def _load_sensing(path: str) -> SensingParams:
    table = read_params(path).get("sensing", {})
    check(table, SENSING, where="sensing", file=path, error=CameraModeError)
    try:
        return SensingParams(**{k: (int(v) if k == "detector_width_px" else float(v)) for k, v in table.items()})
    except CameraModeError as e:
        raise CameraModeError(f"{path}: [sensing] {str(e).removeprefix('sensing: ')}") from None


#: The Z3's sensor width (mm) when params.toml's [camera] does not give one: a 1/2.3" type sensor,
#: 6.17 x 4.55 mm (the type's standard active area).
DEFAULT_SENSOR_WIDTH_MM = 6.17


@dataclass(frozen=True)
class CameraModeSetting:
    """A planner camera mode as a physical camera configuration.

    pitch_deg, yaw_deg: gimbal set-points (deg; yaw ENU, world-fixed); focal_length_mm: the lens
    focal length (mm, real, not 35 mm equivalent); resolution: recorded (width, height) px;
    sensor_width_mm: the sensor's width (mm); ws: the mode's sphere-model weight if the table
    gives one (else None)."""

    pitch_deg: float
    yaw_deg: float
    focal_length_mm: float = 3.9
    resolution: tuple[int, int] = (3840, 2160)
    sensor_width_mm: float = DEFAULT_SENSOR_WIDTH_MM
    ws: float | None = None

    @property
    def pitch_rad(self) -> float:
        return math.radians(self.pitch_deg)

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view (deg): 2 atan(sensor width / (2 focal length))."""
        return math.degrees(2 * math.atan(self.sensor_width_mm / (2 * self.focal_length_mm)))

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view (deg) of the recorded frame (its aspect ratio)."""
        w, h = self.resolution
        return math.degrees(2 * math.atan(math.tan(math.radians(self.hfov_deg) / 2) * h / w))

    @property
    def focal_px(self) -> float:
        """Focal length in pixels of the recorded frame: focal length / pixel pitch."""
        return self.focal_length_mm * self.resolution[0] / self.sensor_width_mm


def body_relative_yaw_deg(world_yaw_deg: float, heading_rad: float) -> float:
    """The gimbal yaw set-point (deg, relative to the airframe's heading, in (-180, 180]) that
    points the camera at world yaw ``world_yaw_deg`` (ENU, 0 east) from heading ``heading_rad``
    (ENU yaw of the body, 0 east): how a vehicle holds a mode's world-fixed yaw."""
    d = (world_yaw_deg - math.degrees(heading_rad)) % 360.0
    return d - 360.0 if d > 180.0 else d


def load_camera_modes(path: Path = M100_PARAMS) -> dict[str, CameraModeSetting]:
    """Every mode of ``[camera_modes]`` in ``path`` (default the M100's params.toml), in file order."""
    return dict(_load(str(Path(path).resolve())))


@lru_cache(maxsize=8)
def _load(path: str) -> tuple[tuple[str, CameraModeSetting], ...]:
    doc = read_params(path)
    for k in doc:  # the other tables are the airframe's (sim.airframe checks them): here only a near miss
        if k != "camera_modes" and nearest(k, ["camera_modes"], cutoff=0.85):
            raise CameraModeError(f"{path}: unknown table [{k}]; did you mean [camera_modes]?")
    table = doc.get("camera_modes", {})
    check(table, CAMERA_MODES, where="camera_modes", file=path, error=CameraModeError)
    sensor = doc.get("camera", {}).get("sensor_width_mm", DEFAULT_SENSOR_WIDTH_MM)
    if not (isinstance(sensor, (int, float)) and math.isfinite(sensor) and sensor > 0):
        raise CameraModeError(f"{path}: camera.sensor_width_mm must be a number > 0 mm, got {sensor!r}")
    out = []
    for name, t in table.items():
        where = f"{path}: camera_modes.{name}"
        f = float(t["focal_length_mm"])
        if not f > 0:
            raise CameraModeError(f"{where}.focal_length_mm must be > 0 mm, got {f:g}")
        reach = _beyond_reach(name, float(t["pitch_deg"]), f, doc)
        if reach:
            raise CameraModeError(f"{path}: {reach}")
        res = t["resolution"]
        if len(res) != 2 or min(res) < 1:
            raise CameraModeError(f"{where}.resolution must be [width, height] pixels > 0, got {res!r}")
        ws = t.get("ws")
        if ws is not None and not 0 < ws <= 1:
            raise CameraModeError(f"{where}.ws must be in (0, 1], got {ws:g}")
        out.append((name, CameraModeSetting(float(t["pitch_deg"]), float(t.get("yaw_deg", 0.0)), f,
                                            (int(res[0]), int(res[1])), float(sensor),
                                            None if ws is None else float(ws))))
    return tuple(out)


def broken_rule(table: str, key: str, value, rule: str) -> str:
    """One line of a physically impossible parameter: ``[table] key = value breaks the rule:
    <rule>`` (the airframe's checks, :func:`scmp_sim.sim.airframe.physical_problem`, word theirs
    so too)."""
    v = f"{value:g}" if isinstance(value, float) else (list(value) if isinstance(value, tuple) else value)
    return f"[{table}] {key} = {v} breaks the rule: {rule}"


def _range(table: dict, lo: str, hi: str) -> tuple[float, float] | None:
    """``(table[lo], table[hi])`` when both are numbers (the airframe's own check words any other
    case), else None."""
    a, b = table.get(lo), table.get(hi)
    ok = all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in (a, b))
    return (float(a), float(b)) if ok else None


def _beyond_reach(name: str, pitch_deg: float, focal_mm: float, doc: dict) -> str | None:
    """Why mode ``name`` is one the gimbal and lens of the same file cannot take (its pitch
    outside ``[gimbal]`` pitch_min_deg..pitch_max_deg, its focal length outside ``[camera]``
    focal_wide_mm..focal_tele_mm), one line; None when it can (or the file gives no range)."""
    g = _range(doc.get("gimbal", {}), "pitch_min_deg", "pitch_max_deg")
    if g and not g[0] <= pitch_deg <= g[1]:
        return broken_rule(f"camera_modes.{name}", "pitch_deg", pitch_deg,
                           f"the gimbal pitches within [gimbal] {g[0]:g}..{g[1]:g} deg")
    z = _range(doc.get("camera", {}), "focal_wide_mm", "focal_tele_mm")
    if z and not z[0] - 1e-9 <= focal_mm <= z[1] + 1e-9:
        return broken_rule(f"camera_modes.{name}", "focal_length_mm", focal_mm,
                           f"the lens zooms within [camera] {z[0]:g}..{z[1]:g} mm")
    return None


def camera_mode(name: str, path: Path = M100_PARAMS, error: type[Exception] = CameraModeError) -> CameraModeSetting:
    """The set-points of mode ``name``: the one lookup of a mode by name (a vehicle's
    ``set_camera_mode`` passes ``error=VehicleError``). A name the table does not define raises
    ``error`` with one line naming the known modes; a bad table raises :class:`CameraModeError`."""
    modes = load_camera_modes(path)
    try:
        return modes[name]
    except KeyError:
        raise error(f"unknown camera mode {name!r}; known: {', '.join(modes)}") from None


def mode_pitches_rad(names, path: Path = M100_PARAMS) -> list[float]:
    """Gimbal pitch (rad) of each of ``names`` (a world's planner modes), or a one-line error
    naming the modes that have no gimbal setting."""
    modes = load_camera_modes(path)
    missing = [m for m in names if m not in modes]
    if missing:
        raise CameraModeError(f"camera mode(s) {', '.join(missing)} of the world have no gimbal setting in "
                              f"{Path(path).name} [camera_modes] (known: {', '.join(modes)})")
    return [modes[m].pitch_rad for m in names]
