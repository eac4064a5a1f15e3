"""The camera risk model's parameters for one world: its physical camera modes and privacy constants.

A :class:`CameraRisk` is what :mod:`.exposure` computes stencils from and what
``scmp_sim.sensing.exposure_meter`` measures frames with: the physical setting of each planner
camera mode (assets/m100/params.toml ``[camera_modes]``, in the planner's mode order) and the
``[privacy]`` constants (DORI levels, weights, yard width, r_low; a world's ``[risk]`` table
overrides them). Its own module so that the risk-model registry (:mod:`.risk_model`) and the
models' computation can both import it.

Imports: :mod:`scmp_sim.vehicle.camera_modes`, :mod:`.city`, :mod:`.presence` (the presence models).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..vehicle.camera_modes import CameraModeSetting, PrivacyParams
from .city import WorldDataError
from .presence import check_presence


@dataclass(frozen=True)
class CameraRisk:
    """The camera risk model of one world: its modes (planner order, by name) and constants."""

    mode_names: tuple[str, ...]
    modes: tuple[CameraModeSetting, ...]
    privacy: PrivacyParams

    def __post_init__(self) -> None:
        if len(self.mode_names) != len(self.modes) or not self.modes:
            raise WorldDataError("camera risk: one physical setting per planner camera mode is needed")
        check_presence(self.privacy.presence, "privacy.presence")

    def mode(self, name: str) -> CameraModeSetting:
        return self.modes[self.mode_names.index(name)]
