"""The perception registry: the one place that turns a perception kind into a Perception.

:data:`PERCEPTIONS` (a :class:`planner.registry.Registry`) holds every kind a run can sense
with; an entry's factory is ``factory(scenario, *, weights, conf, view_radius, model) ->
Perception`` and its capabilities (:class:`PerceptionTraits`) say, before anything is built,
what it needs and what it can share between episodes:

``yolo``: :class:`perception.api.DetectorPerception` over a :class:`perception.detector.Detector`
(the shipped weights, ``scmp_sim.resources.DEFAULT_WEIGHTS``, at the file's operating threshold
unless ``conf`` is given, on the thread policy's torch threads); it reads
pixels and localises into the world's grid map, and its weights (the shared model) load once.
``oracle``: :class:`~scmp_sim.sensing.oracle.OraclePerception` (the grid model's sensing model
and view radius); it reads only the camera's pose.

:func:`kind_needs_images` says, from the kind alone, whether a perception reads pixels, so a run
without a camera stream is refused before it starts. A kind's shared model (:func:`load_model`)
can be loaded once and shared between episodes (``model=``); everything with per-flight state
(the fusion tracker) is new per Perception.

Imports: perception (api, types; torch only when a detector is loaded), planner.registry,
:mod:`scmp_sim.sensing.oracle`, :mod:`scmp_sim.errors`, :mod:`scmp_sim.resources`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from perception.api import DetectorPerception
from perception.types import needs_images
from planner.registry import Registry

from scmp_sim import threads
from scmp_sim.errors import UserError
from scmp_sim.resources import DEFAULT_WEIGHTS
from scmp_sim.sensing.oracle import OraclePerception


@dataclass(frozen=True)
class PerceptionTraits:
    """What a perception kind needs and shares.

    needs_images: it reads camera pixels (a vehicle without a video stream cannot serve it);
    needs_grid: it localises detections into the world's grid map (a world without one cannot
    serve it); load_model: ``load_model(weights, conf) -> model``, the expensive part that
    episodes may share (None: nothing to share)."""

    needs_images: bool
    needs_grid: bool
    load_model: Callable | None = None


def load_detector(weights: str | Path | None = None, conf: float | None = None):
    """The building detector of ``weights`` (default the shipped file) on the thread policy's
    torch threads (:func:`scmp_sim.threads.torch_threads`: its cores; one without a policy)."""
    # torch (through perception.detector) is heavy: loaded only when a run uses YOLO
    from perception.detector import Detector
    from perception.weights import WeightsError

    path = Path(weights) if weights else DEFAULT_WEIGHTS
    try:
        return Detector(path, conf=conf, threads=threads.torch_threads(1))
    except (WeightsError, OSError, ValueError) as e:
        raise UserError(f"detector weights {path}: {e}") from None


def _yolo(scenario, *, weights=None, conf=None, view_radius=None, model=None):
    return DetectorPerception(model if model is not None else load_detector(weights, conf), scenario.grid)


def _oracle(scenario, *, weights=None, conf=None, view_radius=None, model=None):
    return OraclePerception(scenario, view_radius)


#: The perception kinds a run can use.
PERCEPTIONS: Registry[PerceptionTraits] = Registry("perception", UserError, "--perception", PerceptionTraits)
PERCEPTIONS.register("yolo", _yolo, "the shipped YOLO building detector on the camera frames, localised into the grid",
                     capabilities=PerceptionTraits(needs_images(DetectorPerception), True, load_detector))
PERCEPTIONS.register("oracle", _oracle, "ground truth: every region the world's sensing model senses (pose only)",
                     capabilities=PerceptionTraits(needs_images(OraclePerception), False))


def check_perception(kind: str) -> str:
    """The canonical name of perception ``kind``, or a one-line UserError naming the known kinds."""
    return PERCEPTIONS.canonical(kind)


def kind_needs_images(kind: str) -> bool:
    """Whether perception ``kind`` needs camera images (its ``PerceptionTraits.needs_images``,
    read before anything is built: yolo yes, oracle no: it senses from the pose alone)."""
    return PERCEPTIONS.capabilities(kind).needs_images


def load_model(kind: str, weights: str | Path | None = None, conf: float | None = None):
    """The shared model of perception ``kind`` (yolo: its detector), or None for a kind with none."""
    loader = PERCEPTIONS.capabilities(kind).load_model
    return None if loader is None else loader(weights, conf)


def make_perception(kind: str, scenario, weights: str | Path | None = None, conf: float | None = None, *,
                    view_radius: float | None = None, detector=None):
    """A new Perception of ``kind`` for ``scenario``.

    ``detector``: the kind's shared model (:func:`load_model`; yolo: a loaded detector), else it
    is loaded from ``weights`` at ``conf``; a kind that localises needs the scenario's grid map.
    oracle: regions within ``view_radius`` cells (default the scenario's)."""
    entry = PERCEPTIONS.get(kind)
    if entry.capabilities.needs_grid and scenario.grid is None:
        raise UserError(f"world {scenario.name} has no grid map for localisation")
    return entry(scenario, weights=weights, conf=conf, view_radius=view_radius, model=detector)
