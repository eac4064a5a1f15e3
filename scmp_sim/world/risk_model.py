"""Which risk model a world plans against, and the camera model's parameters (light: no numba).

``sphere``: the paper's eq (1), from the world's risk classes (planner.risk). ``camera``: what
the gimbal camera resolves of each region's private area (:mod:`.exposure`), from the physical
camera modes of assets/m100/params.toml and the ``[privacy]`` constants (a world's ``[risk]``
table overrides them).

Imports: :mod:`scmp_sim.vehicle.camera_modes`, :mod:`.city`.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..vehicle.camera_modes import CameraModeSetting, PrivacyParams
from .city import WorldDataError

#: The risk models a world or a command may name.
RISK_MODELS = ("sphere", "camera")


@dataclass(frozen=True)
class CameraRisk:
    """The camera risk model of one world: its modes (planner order, by name) and constants."""

    mode_names: tuple[str, ...]
    modes: tuple[CameraModeSetting, ...]
    privacy: PrivacyParams

    def __post_init__(self) -> None:
        if len(self.mode_names) != len(self.modes) or not self.modes:
            raise WorldDataError("camera risk: one physical setting per planner camera mode is needed")

    def mode(self, name: str) -> CameraModeSetting:
        return self.modes[self.mode_names.index(name)]
