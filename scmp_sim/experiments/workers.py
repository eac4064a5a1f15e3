"""Per-worker caches of the ``--sim`` sweep: what is expensive to make and safe to share.

A worker (a pool process or a Dask worker) runs many missions. It keeps, per process, the
scenario (world import: OSM/GeoJSON parsing, discretisation), the built city meshes and the
detector's weights, so only the first mission of a world pays for them. Everything with
per-flight state (the vehicle, the perception's fusion tracker) is new per episode.

:data:`LOADS` counts what this process loaded; a sim task reports it with its records
(``worker_loads``) so a test can check reuse.

Imports: :mod:`scmp_sim.world` (defaults, mesh), :mod:`scmp_sim.sensing.factory`.
"""

from __future__ import annotations

from scmp_sim.sensing.factory import load_detector, make_perception
from scmp_sim.world.defaults import load_world
from scmp_sim.world.mesh import build_meshes

_WORLDS: dict = {}
_MESHES: dict = {}
_DETECTORS: dict = {}
#: What this process loaded (tests check reuse).
LOADS = {"worlds": 0, "meshes": 0, "detectors": 0}


def cached_world(world: str, data_dir: str | None):
    """The Scenario of ``world`` (a name under worlds/ or a file), imported once per process."""
    key = (world, data_dir)
    if key not in _WORLDS:
        _WORLDS[key] = load_world(world, data_dir)
        LOADS["worlds"] += 1
    return _WORLDS[key]


def cached_meshes(scenario, world: str, data_dir: str | None, cache_dir: str | None):
    """The scenario's city meshes (``build_meshes``: built, or read from the disk cache
    ``cache_dir``), once per process; the caller checked the world has a city."""
    key = (world, data_dir, cache_dir)
    if key not in _MESHES:
        _MESHES[key] = build_meshes(scenario.city, cache_dir)
        LOADS["meshes"] += 1
    return _MESHES[key]


def cached_detector(weights: str | None = None):
    """The YOLO building detector of ``weights`` (default the shipped file), loaded once per process."""
    if weights not in _DETECTORS:
        _DETECTORS[weights] = load_detector(weights)
        LOADS["detectors"] += 1
    return _DETECTORS[weights]


def cached_perception(kind: str, scenario, view_radius: float, weights: str | None = None):
    """A fresh Perception per episode: ``oracle`` sees the regions within ``view_radius`` cells;
    ``yolo`` runs over the process's shared detector (:func:`cached_detector`)."""
    # a world without a grid map fails in make_perception before any weights are loaded
    detector = cached_detector(weights) if kind == "yolo" and scenario.grid is not None else None
    return make_perception(kind, scenario, weights, view_radius=view_radius, detector=detector)
