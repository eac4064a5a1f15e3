"""The camera-mode table: what each planner camera mode means to the gimbal camera.

A planner camera mode is a name (``nominal``, ``privacy``, ...; the world's ``[camera]`` table
gives its risk weight ws) and, in ``assets/m100/params.toml [camera_modes]``, gimbal set-points:
pitch (deg, -90 straight down, +30 the Z3's upper stop), yaw relative to the heading (deg) and the
horizontal field of view (deg). This module is the one parser of that table; the simulator, the
MAVLink vehicle, the mission loop and the grid replay read it from here. The table is checked
against :data:`CAMERA_MODES` (every mode needs ``pitch_deg`` and ``hfov_deg``, ``yaw_deg``
defaults to 0; any other key is an error naming the nearest known one).

Imports: the standard library, :mod:`scmp_sim.errors`, :mod:`scmp_sim.resources`,
:mod:`scmp_sim.schema`.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from scmp_sim.errors import UserError
from scmp_sim.resources import M100_PARAMS
from scmp_sim.schema import NUMBER, Table, check, nearest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


class CameraModeError(UserError):
    """A camera mode that the table does not define, or a malformed table (one line)."""


#: ``[camera_modes]``: any mode name -> its gimbal set-points (degrees).
CAMERA_MODES = Table(values=Table({"pitch_deg": NUMBER, "yaw_deg": NUMBER, "hfov_deg": NUMBER},
                                  required=("pitch_deg", "hfov_deg")))


@dataclass(frozen=True)
class CameraModeSetting:
    """A planner camera mode as gimbal set-points (degrees)."""

    pitch_deg: float
    yaw_deg: float
    hfov_deg: float

    @property
    def pitch_rad(self) -> float:
        return math.radians(self.pitch_deg)


def load_camera_modes(path: Path = M100_PARAMS) -> dict[str, CameraModeSetting]:
    """Every mode of ``[camera_modes]`` in ``path`` (default the M100's params.toml), in file order."""
    return dict(_load(str(Path(path).resolve())))


@lru_cache(maxsize=8)
def _load(path: str) -> tuple[tuple[str, CameraModeSetting], ...]:
    try:
        doc = tomllib.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise CameraModeError(f"{path} [camera_modes]: {e}") from None
    for k in doc:  # the other tables are the airframe's (sim.airframe checks them): here only a near miss
        if k != "camera_modes" and nearest(k, ["camera_modes"], cutoff=0.85):
            raise CameraModeError(f"{path}: unknown table [{k}]; did you mean [camera_modes]?")
    table = doc.get("camera_modes", {})
    check(table, CAMERA_MODES, where="camera_modes", file=path, error=CameraModeError)
    return tuple((name, CameraModeSetting(float(t["pitch_deg"]), float(t.get("yaw_deg", 0.0)), float(t["hfov_deg"])))
                 for name, t in table.items())


def camera_mode(name: str, path: Path = M100_PARAMS) -> CameraModeSetting:
    """The set-points of mode ``name``; a one-line :class:`CameraModeError` naming the known modes."""
    modes = load_camera_modes(path)
    try:
        return modes[name]
    except KeyError:
        raise CameraModeError(f"unknown camera mode {name!r}; known: {', '.join(modes)}") from None


def mode_pitches_rad(names, path: Path = M100_PARAMS) -> list[float]:
    """Gimbal pitch (rad) of each of ``names`` (a world's planner modes), or a one-line error
    naming the modes that have no gimbal setting."""
    modes = load_camera_modes(path)
    missing = [m for m in names if m not in modes]
    if missing:
        raise CameraModeError(f"camera mode(s) {', '.join(missing)} of the world have no gimbal setting in "
                              f"{Path(path).name} [camera_modes] (known: {', '.join(modes)})")
    return [modes[m].pitch_rad for m in names]
