"""The risk-model registry: which model a world plans against, and the camera model's parameters
(light: no numba until a camera model is built).

:data:`RISK_MODELS` (a :class:`planner.registry.Registry`) holds every model a world file
(``[risk] model``) or a command (``--risk-model``) may name. An entry's factory builds what the
planner needs from the city beyond the risk classes: ``factory(gmap, world, camera_risk) ->
build | None``, a build carrying ``stencils`` (:class:`planner.model.RegionStencils`, the data the
planner scatters), ``areas`` and ``levels`` (the DORI level field), or None where the planner's
own eq (1) from the classes is the model. Its capabilities (:class:`RiskModelTraits`) say what it
needs and how the outputs show it.

``sphere``: the paper's eq (1), from the world's risk classes (planner.risk). ``camera``: what
the gimbal camera resolves of each region's private area (:mod:`.exposure`), from the physical
camera modes of assets/m100/params.toml and the ``[privacy]`` constants (a world's ``[risk]``
table overrides them).

Imports: numpy, :mod:`planner.registry`, :mod:`.camera_risk`, :mod:`.city`; inside the camera
model's factory :mod:`.exposure` (numba).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.registry import Registry

from .camera_risk import CameraRisk
from .city import WorldDataError

__all__ = ["DEFAULT_RISK_MODEL", "RISK_MODELS", "CameraRisk", "RiskModelTraits", "risk_model_traits"]


@dataclass(frozen=True)
class RiskModelTraits:
    """What a risk model needs and how the outputs show it.

    needs_city: it needs buildings and their private areas (a pure grid world cannot plan with
    it); needs_camera_modes: every planner camera mode needs its physical setting (params.toml
    [camera_modes]); r_high_spheres: a region's risk is eq (1)'s sphere, so the viewers draw the
    r_high spheres (else only the r_low zones, presence denied, and the yards); region_split:
    the planner's risk is a sum of per-region stencils whose split the mission loop logs per step
    (``region_risk``), which the privacy report sums per region; sensing: the grid sensing model
    (a name of :data:`planner.sensing.SENSING_MODELS`) a world planning with it senses with when
    neither the command nor the world file names one: the model whose geometry matches (the
    sphere model's view radius R; the camera model's camera)."""

    needs_city: bool
    needs_camera_modes: bool
    r_high_spheres: bool
    region_split: bool
    sensing: str = "radius"


def _sphere(gmap, world, camera_risk):
    """eq (1) is the planner's own (planner.risk, from the risk classes): nothing to build."""
    return None


def _camera(gmap, world, camera_risk):
    """The camera model's stencils, private areas and DORI levels (disk-cached)."""
    # numba kernel: heavy, only for the camera model
    from .exposure import camera_stencils

    h = np.array([rc.h for rc in world.risk_classes], dtype=np.float64)
    return camera_stencils(gmap, world.region_centres, world.region_classes, h, camera_risk)


#: The risk models: factory(gmap, world, camera_risk) -> a stencil build or None.
RISK_MODELS: Registry[RiskModelTraits] = Registry("risk model", WorldDataError, "--risk-model", RiskModelTraits)
RISK_MODELS.register("sphere", _sphere, "the paper's eq (1): risk spheres r_high around each region's centre cell",
                     capabilities=RiskModelTraits(needs_city=False, needs_camera_modes=False, r_high_spheres=True,
                                                  region_split=False, sensing="radius"))
RISK_MODELS.register("camera", _camera, "what the gimbal camera resolves of each region's yard, in DORI levels",
                     capabilities=RiskModelTraits(needs_city=True, needs_camera_modes=True, r_high_spheres=False,
                                                  region_split=True, sensing="camera"))

#: A world file's model when its ``[risk] model`` is absent: the paper's.
DEFAULT_RISK_MODEL = "sphere"


def risk_model_traits(name: str | None) -> RiskModelTraits:
    """The traits of risk model ``name``; an empty or unknown name (a log written before runs
    recorded their model) reads as :data:`DEFAULT_RISK_MODEL`."""
    entry = RISK_MODELS.find(name) if name else None
    return (entry or RISK_MODELS[DEFAULT_RISK_MODEL]).capabilities
