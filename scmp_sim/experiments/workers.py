"""Per-worker caches of the ``--sim`` sweep: what is expensive to make and safe to share.

A worker (a pool process or a Dask worker) runs many missions. It keeps, per process, the
scenario (world import: OSM/GeoJSON parsing, discretisation; per risk model), the built city
meshes, the perception's shared model (the detector's weights) and, for ``experiment city``, each world's ground truth
(planner.episode.GroundTruth: start/goal independent) and DORI level field, so only the first
episode of a world pays for them. Everything with
per-flight state (the vehicle, the perception's fusion tracker) is new per episode.

:data:`LOADS` counts what this process loaded; a sim task reports it with its records
(``worker_loads``) so a test can check reuse.

Imports: numpy, :mod:`planner.episode`, :mod:`scmp_sim.world` (defaults, mesh; exposure, numba,
inside :func:`cached_levels`), :mod:`scmp_sim.sensing.factory`.
"""

from __future__ import annotations

import numpy as np

from planner.episode import GroundTruth
from scmp_sim.errors import UserError
from scmp_sim.sensing.factory import load_model, make_perception
from scmp_sim.world.defaults import load_world
from scmp_sim.world.mesh import build_meshes

_WORLDS: dict = {}
_MESHES: dict = {}
_MODELS: dict = {}
_TRUTHS: dict = {}
_LEVELS: dict = {}
#: What this process loaded (tests check reuse).
LOADS = {"worlds": 0, "meshes": 0, "detectors": 0}


def cached_world(world: str, data_dir: str | None, risk_model: str | None = None, sensing: str | None = None,
                 noise: dict | None = None):
    """The Scenario of ``world`` (a name under worlds/ or a file; 'default' the embedded flight
    default) under ``risk_model`` and grid sensing model ``sensing`` (None: the world file's) and
    the noise settings ``noise`` (``noise_model``, ``noise_weight``, ``time_of_day`` of
    ``load_world``; None or absent keys: the defaults), imported once per process."""
    noise = {k: v for k, v in (noise or {}).items() if v is not None}
    key = (world, data_dir, risk_model, sensing, tuple(sorted(noise.items())))
    if key not in _WORLDS:
        _WORLDS[key] = load_world(world, data_dir, risk_model=risk_model, sensing=sensing, **noise)
        LOADS["worlds"] += 1
    return _WORLDS[key]


def cached_truth(scenario) -> GroundTruth:
    """The scenario's true risk fields and forbidden cells (they do not depend on start/goal)."""
    key = id(scenario)
    if key not in _TRUTHS:
        _TRUTHS[key] = (scenario, GroundTruth(scenario.mission))   # the scenario kept: its id stays unique
    return _TRUTHS[key][1]


def cached_levels(scenario) -> np.ndarray:
    """The scenario's DORI level field ((K, X, Y, Z) int8, planner mode order; -1 none): the camera
    model's own when it plans, else ``camera_stencils`` run for the world's modes on the same grid
    (disk-cached like every stencil build), so the sphere model is measured in the same units."""
    if scenario.camera_build is not None:
        return scenario.camera_build.levels
    key = id(scenario)
    if key not in _LEVELS:
        if scenario.camera_risk is None or scenario.grid is None:
            raise UserError(f"world {scenario.name}: no physical camera modes or no city, so seconds at each DORI "
                            "level cannot be measured")
        # numba kernel: heavy, only for experiment city under the sphere model
        from scmp_sim.world.exposure import camera_stencils

        w = scenario.mission.world
        h = np.array([rc.h for rc in w.risk_classes], dtype=np.float64)
        build = camera_stencils(scenario.grid, w.region_centres, w.region_classes, h, scenario.camera_risk)
        _LEVELS[key] = (scenario, build.levels)
    return _LEVELS[key][1]


def cached_meshes(scenario, world: str, data_dir: str | None, cache_dir: str | None):
    """The scenario's city meshes (``build_meshes``: built, or read from the disk cache
    ``cache_dir``), once per process; the caller checked the world has a city."""
    key = (world, data_dir, cache_dir)
    if key not in _MESHES:
        _MESHES[key] = build_meshes(scenario.city, cache_dir)
        LOADS["meshes"] += 1
    return _MESHES[key]


def cached_model(kind: str, weights: str | None = None):
    """Perception ``kind``'s shared model (``PerceptionTraits.load_model``; yolo: the detector of
    ``weights``, default the shipped file), loaded once per process; None for a kind with none."""
    key = (kind, weights)
    if key not in _MODELS:
        _MODELS[key] = load_model(kind, weights)
        LOADS["detectors"] += _MODELS[key] is not None
    return _MODELS[key]


def cached_perception(kind: str, scenario, view_radius: float, weights: str | None = None):
    """A fresh Perception per episode (its per-flight state new), over the process's shared model
    of its kind (:func:`cached_model`; the oracle has none and sees the regions within
    ``view_radius`` cells)."""
    # a world without a grid map fails in make_perception before any weights are loaded
    model = cached_model(kind, weights) if scenario.grid is not None else None
    return make_perception(kind, scenario, weights, view_radius=view_radius, detector=model)
