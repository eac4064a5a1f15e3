"""The perception factory: the one place that turns a perception kind into a Perception.

``yolo``: :class:`perception.api.DetectorPerception` over a :class:`perception.detector.Detector`
(the shipped weights, ``scmp_sim.resources.DEFAULT_WEIGHTS``, at the file's operating threshold
unless ``conf`` is given, one torch thread: the mission is a single-threaded loop);
``oracle``: :class:`~scmp_sim.sensing.oracle.OraclePerception` (the grid model's view radius).
:func:`kind_needs_images` says, from the kind alone, whether a perception reads pixels (yolo) or
only the camera's pose (oracle), so a run without a camera stream is refused before it starts.

A detector (its weights) can be loaded once and shared between episodes (:func:`load_detector`,
``detector=``); everything with per-flight state (the fusion tracker) is new per Perception.

Imports: perception (api, types; torch only when a detector is loaded), :mod:`scmp_sim.sensing.oracle`,
:mod:`scmp_sim.errors`, :mod:`scmp_sim.resources`.
"""

from __future__ import annotations

from pathlib import Path

from perception.api import DetectorPerception
from perception.types import needs_images

from scmp_sim.errors import UserError
from scmp_sim.resources import DEFAULT_WEIGHTS
from scmp_sim.sensing.oracle import OraclePerception

#: The perception kinds a run can use, and the class each builds.
KINDS = {"yolo": DetectorPerception, "oracle": OraclePerception}
PERCEPTIONS = tuple(KINDS)


def check_perception(kind: str) -> str:
    """``kind`` lower-cased, or a one-line UserError naming the known kinds."""
    k = str(kind).strip().lower()
    if k not in PERCEPTIONS:
        raise UserError(f"--perception must be one of {', '.join(PERCEPTIONS)}, got {kind!r}")
    return k


def kind_needs_images(kind: str) -> bool:
    """Whether perception ``kind`` needs camera images (its class's ``needs_images``, read
    before anything is built: yolo yes, oracle no: it senses from the pose alone)."""
    return needs_images(KINDS[check_perception(kind)])


def load_detector(weights: str | Path | None = None, conf: float | None = None):
    """The building detector of ``weights`` (default the shipped file) on one torch thread."""
    # torch (through perception.detector) is heavy: loaded only when a run uses YOLO
    from perception.detector import Detector
    from perception.weights import WeightsError

    path = Path(weights) if weights else DEFAULT_WEIGHTS
    try:
        return Detector(path, conf=conf, threads=1)
    except (WeightsError, OSError, ValueError) as e:
        raise UserError(f"detector weights {path}: {e}") from None


def make_perception(kind: str, scenario, weights: str | Path | None = None, conf: float | None = None, *,
                    view_radius: float | None = None, detector=None):
    """A new Perception of ``kind`` for ``scenario``.

    yolo: over ``detector`` if given (shared weights), else a detector loaded from ``weights``
    at ``conf``; the scenario needs a grid map for localisation. oracle: regions within
    ``view_radius`` cells (default the scenario's)."""
    kind = check_perception(kind)
    if kind == "oracle":
        return OraclePerception(scenario, view_radius)
    if scenario.grid is None:
        raise UserError(f"world {scenario.name} has no grid map for localisation")
    return DetectorPerception(detector if detector is not None else load_detector(weights, conf), scenario.grid)
