"""Grid-level mission loop and its metrics (the paper's Section V.B).

Each step: sense (the mission's grid sensing model, :mod:`planner.sensing`; the paper's: every
private region whose centre is within the view radius R, Euclidean in cells, of the UAV becomes
known; ``camera``: the regions the camera's frame in the mode flown finds; obstacles are known
from the start), plan (the planner's
``step``), then move one cell with the planned camera mode. The loop stops at the goal, when the
planner aborts (no safe trajectory), on a collision, or after a hard cap of steps.

Metrics (all over the flown steps, i.e. the cells entered after the start):

* ``risk``: accumulated PR of eq (2) over the *true* regions with the camera mode actually used.
* ``steps``: completion time tau_{s,e} in steps (cells moved).
* ``intrusion_rate``: share of flown steps inside some true region's r_high sphere (d <= r_high;
  under a stencil risk model: where some region's nominal stencil is > 0, ``risk.inside_mask``).
* ``exposure_rate``: share of flown steps inside some r_high sphere with the camera nominal.
* ``reconfiguration_rate``: share of flown steps with a non-nominal camera mode.
* ``replanning_rate``: share of planning steps whose trajectory differs from the one planned at
  the previous step (its tail after the move): the UAV changed where it will fly.
* ``replan_attempt_rate``: share of planning steps that solved a replanning problem at all
  (SC-MP/PP: U of eq 5 was not empty; EXACT: every step; SC: never). The authors' public code
  counts these attempts.
* ``plan_time_*``: wall time of the planner's ``step`` calls, seconds.
* ``intrusions``: the count behind ``intrusion_rate`` (= intrusions / steps).
* ``status``: ``reached``, ``infeasible`` (no reference path, or the planner aborted),
  ``collision`` (entered an obstacle or a true r_low zone) or ``timeout``.
* ``loops_cut``: plans whose loop back to the current cell was cut (``loop_check=on``).

``choices`` (:class:`planner.choices.Choices`, default the paper's) switches the loop's choices
of the authors' code: ``sense_in_privacy=off`` senses nothing while the camera is in a
non-nominal mode; ``loop_check=on``: where the cells ahead start with a run of known risk that
leads straight back to the current cell, that loop is cut and the rest of the plan is flown with
no more sensing or replanning; ``intrusion_cells=interior`` leaves
the goal (and, as always, the start) out of the intrusion count. A plan may jump (two cells
that are not neighbours, ``failed_segment=skip``): the jump is one move.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .choices import Choices
from .exact import Infeasible
from .model import GridWorld
from .online import Knowledge, Mission, OnlinePlanner, StepInfo, Trajectory
from .risk import inside_mask, true_fields
from .sensing import SENSING_MODELS, make_sensor


@dataclass(frozen=True, eq=False)
class EpisodeResult:
    planner: str
    status: str
    steps: int
    risk: float
    intrusion_rate: float
    exposure_rate: float
    reconfiguration_rate: float
    replanning_rate: float
    replan_attempt_rate: float
    plan_time_mean_s: float
    plan_time_median_s: float
    plan_time_max_s: float
    detail: str = ""
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))
    modes: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int8))
    reference: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))
    intrusions: int = 0  # flown cells counted as intrusions (intrusion_rate = intrusions / steps)
    loops_cut: int = 0   # loop_check: plans whose loop back to the current cell was cut
    #: true regions known at the end (prior included), and believed regions that do not exist
    #: added by the sensor's false alarms (``camera-detector``; 0 for the other models)
    regions_known: int = 0
    false_alarms: int = 0

    @property
    def reached(self) -> bool:
        return self.status == "reached"

    def metrics(self) -> dict:
        return {k: getattr(self, k) for k in (
            "planner", "status", "steps", "risk", "intrusion_rate", "intrusions", "loops_cut", "exposure_rate",
            "reconfiguration_rate", "replanning_rate", "replan_attempt_rate", "plan_time_mean_s",
            "plan_time_median_s", "plan_time_max_s")}


class GroundTruth:
    """True-world lookups shared by all planners run on one world (computed once)."""

    def __init__(self, mission: Mission):
        w = mission.world
        self.fields = true_fields(w, mission.camera)
        self.inside = inside_mask(w, mission.camera)
        self.forbidden = w.obstacles | ~np.isfinite(self.fields[mission.camera.nominal])


def _loop_back(traj: Trajectory, knowledge: Knowledge) -> Trajectory | None:
    """``loop_check``: the plan with its loop cut out, if the cells ahead start with a run of
    known risk that leads straight back to the current cell (the authors' code: a segment
    ending on the current cell); else None."""
    cells = traj.cells
    if len(cells) < 3:
        return None
    risky = knowledge.cost_nominal()[cells[1:, 0], cells[1:, 1], cells[1:, 2]] > 0
    if not risky[0]:
        return None
    after = np.flatnonzero(~risky)
    if len(after) == 0:
        return None
    j = int(after[0]) + 1  # the first cell after the risky run
    if not np.array_equal(cells[j], cells[0]):
        return None
    return Trajectory(np.concatenate([cells[:1], cells[j + 1:]]), np.concatenate([traj.modes[:1], traj.modes[j + 1:]]))


def run_episode(mission: Mission, planner: OnlinePlanner, prior: np.ndarray, view_radius: float,
                truth: GroundTruth | None = None, max_steps: int | None = None,
                record: bool = False, choices: Choices | None = None, sensing: str | None = None,
                seed: int = 0) -> EpisodeResult:
    """Fly one grid mission with ``planner``; ``prior`` marks the regions known before flight.
    ``choices``: the loop's and the metric's choices (module docstring); ``sensing``: the grid
    sensing model (:data:`planner.sensing.SENSING_MODELS`; None: the mission's, ``mission.sensing``);
    ``seed``: the draws of a sensing model that draws (``camera-detector``). Its false alarms
    become believed regions appended to the knowledge's world (never to the truth scored)."""
    ch = choices or Choices()
    world = mission.world
    truth = truth or GroundTruth(mission)
    knowledge = Knowledge(world, mission.camera, prior)
    model = mission.sensing if sensing is None else sensing
    sensor = make_sensor(world, view_radius, model, seed=seed)
    reports_false = SENSING_MODELS.capabilities(model).false_alarms
    phantoms: list[tuple[int, int, int]] = []
    phantom_class = int(np.argmax(np.bincount(world.region_classes))) if world.n_regions else 0
    nominal = mission.camera.nominal
    cap = max_steps if max_steps is not None else int(4 * mission.budget.t_plan) + 10

    # The reference is planned offline, from the prior map only; sensing starts at step 0.
    ref = planner.start(mission, knowledge)
    if isinstance(ref, Infeasible):
        return EpisodeResult(planner.name, "infeasible", 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                             detail=f"reference: {ref}")
    reference = ref.cells.copy()
    traj: Trajectory = ref
    pos = tuple(world.start)
    flown_cells = [pos]
    flown_modes = [int(traj.modes[0])]
    times: list[float] = []
    replans = 0
    attempts = 0
    status, detail = "reached", ""
    t = 0
    frozen = False  # loop_check: the rest of a cut plan is flown as it is
    loops_cut = 0
    while pos != tuple(world.goal):
        if t >= cap:
            status, detail = "timeout", f"not at the goal after {cap} steps"
            break
        if not frozen:
            if ch.sense_in_privacy or int(traj.modes[0]) == nominal:
                found = sensor.sense(pos, int(traj.modes[0]))
                new_fa = [tuple(int(v) for v in c) for c in sensor.last_false_alarms] if reports_false else []
                new_fa = [c for c in new_fa if c not in phantoms]
                if new_fa:
                    # a believed region that does not exist: the knowledge's world grows by it
                    phantoms.extend(new_fa)
                    known = np.zeros(world.n_regions + len(phantoms), dtype=bool)
                    known[:world.n_regions] = knowledge.known[:world.n_regions]
                    known[world.n_regions:] = True
                    bw = world.with_extra_regions(np.array(phantoms, dtype=np.int64),
                                                  np.full(len(phantoms), phantom_class, dtype=np.int64))
                    knowledge = Knowledge(bw, mission.camera, known)
                knowledge.detect(found)
            else:
                knowledge.in_view = np.zeros(0, dtype=np.int64)  # the camera is off: nothing in view
            if ch.loop_check:
                cut = _loop_back(traj, knowledge)
                if cut is not None:
                    traj, frozen = cut, True
                    loops_cut += 1
        if frozen:
            new, info = traj, StepInfo()
        else:
            t0 = time.perf_counter()
            new, info = planner.step(t, traj, knowledge)
            times.append(time.perf_counter() - t0)
        if info.aborted:
            status, detail = "infeasible", info.detail
            break
        if not np.array_equal(new.cells, traj.cells):
            replans += 1
        if info.segments > 0 or info.full_replan:
            attempts += 1
        if new.steps < 1:
            status, detail = "infeasible", "planner returned no move"
            break
        nxt = tuple(int(v) for v in new.cells[1])
        mode = int(new.modes[1])
        flown_cells.append(nxt)
        flown_modes.append(mode)
        t += 1
        if truth.forbidden[nxt]:
            status, detail = "collision", f"entered forbidden cell {nxt} at step {t}"
            pos = nxt
            break
        pos = nxt
        traj = Trajectory(new.cells[1:], new.modes[1:])

    cells = np.array(flown_cells, dtype=np.int64)
    modes = np.array(flown_modes, dtype=np.int8)
    fc, fm = cells[1:], modes[1:]
    n = len(fc)
    if n:
        risk = float(np.sum(truth.fields[fm, fc[:, 0], fc[:, 1], fc[:, 2]]))
        inside = truth.inside[fc[:, 0], fc[:, 1], fc[:, 2]]
        counted = inside.copy()
        if ch.intrusion_cells == "interior" and tuple(fc[-1]) == tuple(world.goal):
            counted[-1] = False
        intrusions = int(counted.sum())
        intrusion = intrusions / n
        exposure = float(np.mean(inside & (fm == nominal)))
        reconf = float(np.mean(fm != nominal))
    else:
        risk = intrusion = exposure = reconf = 0.0
        intrusions = 0
    tarr = np.array(times) if times else np.zeros(1)
    return EpisodeResult(
        planner.name, status, n, risk, intrusion, exposure, reconf,
        replans / len(times) if times else 0.0,
        attempts / len(times) if times else 0.0,
        float(tarr.mean()), float(np.median(tarr)), float(tarr.max()), detail,
        cells if record else np.zeros((0, 3), dtype=np.int64),
        modes if record else np.zeros(0, dtype=np.int8),
        reference if record else np.zeros((0, 3), dtype=np.int64),
        intrusions=intrusions, loops_cut=loops_cut,
        regions_known=int(knowledge.known[:world.n_regions].sum()), false_alarms=len(phantoms),
    )
