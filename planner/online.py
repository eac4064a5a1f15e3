"""Online planners: SC-MP (Algorithm 1) and the baselines PP, SC, EXACT, EXACT-NOCAM.

All planners share one interface, :class:`OnlinePlanner`: ``start`` plans the reference
trajectory from the prior map, ``step`` is called once per time step after sensing, with the
trajectory planned at the previous step (whose first cell is the current position), and returns
the trajectory to follow from now on. The mission loop (grid level in :mod:`planner.episode`,
physical in ``scmp_sim``) then moves to ``cells[1]`` with camera mode ``modes[1]``.

Decisions on what the paper leaves open (Algorithm 1), each applied by :class:`SCMP`:

* U (eq 5) holds the trajectory cells after the current one whose known risk at ws_0 is > 0,
  plus cells now known to be forbidden (obstacles, r_low zones: risk inf), so that a trajectory
  through a newly known obstacle is also repaired.
* A segment U_1 = p_{i+1..j-1} is replanned from p_i to p_j. If it runs to the end of the
  trajectory (the goal itself is risky), p_j is the goal and the goal's own risk is counted in
  (7)/(8); otherwise p_j is risk-free and counting it changes nothing.
* Windows follow eq (6) with tau_{s,i} = elapsed steps + i and tau_{j,e} = the steps from p_j
  to the goal on the current trajectory, which already includes earlier spliced segments.
* Line 1 resets the camera plan to nominal each step (omega_t = omega_t^0): segments that needed
  (8) at the last step are in U again and re-solved, so the camera plan is always current.
* After U_1 is replaced, scanning resumes at p_j (U = U - U_1); the new segment's own cells are
  not re-examined in the same step (with (8) they may keep a non-zero risk by design).
* If neither (7) nor (8) has a solution, the old segment is kept and its camera set to the least
  risky allowed mode per cell. If that old segment enters a forbidden cell, the planner falls
  back to a full-horizon (8) from the current position; if that fails too, the step reports
  ``aborted`` (no safe trajectory exists within the budget) and the mission loop stops.
* Start or goal inside a risk zone: the current cell is never in U (its risk is already
  incurred); a risky goal is handled as above. A start inside an r_low zone may be left.

The authors' public code decides several of these otherwise; each of its decisions is a choice
of :mod:`planner.choices` that :class:`SCMP` takes (``trigger``, ``segment_map``,
``late_detour``, ``failed_segment``), the defaults being the decisions above.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .choices import Choices
from .exact import Infeasible, Plan, Window, phi, solve
from .model import CameraConfig, GridWorld, PlannerInputError, TimeBudget, manhattan
from .registry import Registry
from .risk import RiskMap
from .sensing import DEFAULT_SENSING


@dataclass(frozen=True, eq=False)
class Mission:
    """A grid mission: the true world, the time budget and the camera's modes."""

    world: GridWorld
    budget: TimeBudget
    camera: CameraConfig = field(default_factory=CameraConfig)
    #: Cells the offline reference path must pass through, in order (e.g. an operator's
    #: straight-line survey route, as in the paper's field test); empty: free reference.
    via: tuple[tuple[int, int, int], ...] = ()
    #: True: a mission only to be described (``scmp-sim world info`` of a world whose start or
    #: goal is not free, to show what to fix): start and goal are not checked here, and
    #: :func:`reference_plan` refuses it with the endpoint check's one line.
    describe_only: bool = False
    #: The grid sensing model the mission senses with (a name of
    #: :data:`planner.sensing.SENSING_MODELS`): what :func:`planner.episode.run_episode` and the
    #: oracle use unless told otherwise; the world layer sets it (``camera`` under the camera model).
    sensing: str = DEFAULT_SENSING

    def __post_init__(self) -> None:
        if not self.describe_only:
            self.world.check_endpoints()
        for c in self.via:
            if not self.world.in_bounds(c):
                raise PlannerInputError(f"mission: via cell {tuple(c)} lies outside the grid {self.world.shape}")
            if self.world.obstacles[tuple(c)]:
                raise PlannerInputError(f"mission: via cell {tuple(c)} is inside an obstacle")


class Knowledge:
    """What the UAV knows: the obstacle grid and the detected private regions (a RiskMap).

    The planning costs derived from it (inf on obstacles) are cached per RiskMap version, so a
    step that detects nothing costs no field work.
    """

    def __init__(self, world: GridWorld, camera: CameraConfig, prior: np.ndarray | None = None,
                 obstacles: np.ndarray | None = None):
        self.world = world
        self.camera = camera
        self.obstacles = world.obstacles if obstacles is None else np.asarray(obstacles, dtype=bool)
        self.risk = RiskMap(world, camera, prior)
        #: the regions sensed at the last :meth:`detect` (known before or not): what is in view
        self.in_view = np.zeros(0, dtype=np.int64)
        self._cache: dict[str, tuple[int, object]] = {}

    @property
    def known(self) -> np.ndarray:
        return self.risk.known

    def detect(self, region_ids: np.ndarray) -> np.ndarray:
        """Add detected regions (ids into the world); returns the ids that were new.

        The cached planning costs are patched inside the new regions' box only, so a detection
        costs the size of its stencils, not of the grid.
        """
        before = self.risk.version
        self.in_view = np.asarray(region_ids, dtype=np.int64).reshape(-1)
        new = self.risk.add(region_ids)
        if len(new) and self._cache:
            box = self.risk.box_of(new)
            for key, (version, value) in list(self._cache.items()):
                if version != before:
                    del self._cache[key]  # stale for another reason: rebuild on demand
                    continue
                if key == "nominal":
                    value[box] = np.where(self.obstacles[box], np.inf, self.risk.nominal[box])
                else:
                    best, modes = self.risk.best_allowed(box)
                    value[0][box] = np.where(self.obstacles[box], np.inf, best)
                    value[1][box] = modes
                self._cache[key] = (self.risk.version, value)
        return new

    def _cached(self, key: str, make):
        v = self._cache.get(key)
        if v is None or v[0] != self.risk.version:
            v = (self.risk.version, make())
            self._cache[key] = v
        return v[1]

    def cost_nominal(self) -> np.ndarray:
        """Known eq (2) field at ws_0 with obstacles as inf: the cost of (4) and (7)."""
        return self._cached("nominal", lambda: np.where(self.obstacles, np.inf, self.risk.nominal))

    def cost_best(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-cell least risk over the allowed modes, obstacles inf, and that mode: cost of (8)."""
        def make():
            best, modes = self.risk.best_allowed()
            return np.where(self.obstacles, np.inf, best), modes
        return self._cached("best", make)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Cells (n+1, 3) from the current position to the goal and the camera mode in each cell
    (modes[k] is the mode while in cells[k]; modes[0] is the current one)."""

    cells: np.ndarray
    modes: np.ndarray

    @property
    def steps(self) -> int:
        return len(self.cells) - 1

    @staticmethod
    def from_plan(plan: Plan, mode0: int) -> "Trajectory":
        return Trajectory(plan.path.copy(), np.concatenate([[mode0], plan.modes]).astype(np.int8))


@dataclass(frozen=True)
class StepInfo:
    """What one planning step did, for the replanning/reconfiguration metrics."""

    segments: int = 0          # maximal risky segments found (|U| split into runs)
    solved_by_7: int = 0       # segments replaced by a risk-free (7) solution
    solved_by_8: int = 0       # segments that needed the camera (8)
    kept: int = 0              # segments with no solution, kept as they were
    full_replan: bool = False  # fell back to a full-horizon solve
    aborted: bool = False      # no safe trajectory exists: the mission must stop
    detail: str = ""


class OnlinePlanner(Protocol):
    name: str

    def start(self, mission: Mission, knowledge: Knowledge) -> Trajectory | Infeasible: ...

    def step(self, t: int, traj: Trajectory, knowledge: Knowledge) -> tuple[Trajectory, StepInfo]: ...


def full_window(budget: TimeBudget, elapsed: int) -> Window:
    """Eq (3) window at step t: T_opt = T_b - tau_{s,t}, T_plan = (1 + delta) T_b - tau_{s,t}."""
    return Window(budget.t_b - elapsed, budget.t_plan - elapsed, budget.eta, budget.objective)


def reference_plan(mission: Mission, knowledge: Knowledge) -> Plan | Infeasible:
    """The offline reference path: problem (4) on the prior map (known obstacles and regions).

    With ``mission.via`` the path is solved leg by leg through the via cells; each leg may use
    the budget left after the Manhattan distance of the legs after it.
    """
    if mission.describe_only:
        mission.world.check_endpoints()
    cost = knowledge.cost_nominal()
    w = mission.world
    if not mission.via:
        return solve(cost, w.start, w.goal, full_window(mission.budget, 0))
    stops = [tuple(w.start), *[tuple(int(v) for v in c) for c in mission.via], tuple(w.goal)]
    rest = [sum(manhattan(stops[k], stops[k + 1]) for k in range(i + 1, len(stops) - 1)) for i in range(len(stops) - 1)]
    used, risk, paths = 0, 0.0, [np.array([stops[0]], dtype=np.int64)]
    for i in range(len(stops) - 1):
        b = mission.budget
        leg = solve(cost, stops[i], stops[i + 1],
                    Window(b.t_b - used - rest[i], b.t_plan - used - rest[i], b.eta, b.objective))
        if isinstance(leg, Infeasible):
            return Infeasible(leg.reason, f"reference leg {i + 1} to {stops[i + 1]}: {leg.detail}")
        paths.append(leg.path[1:])
        used += leg.steps
        risk += leg.risk
    path = np.concatenate(paths)
    ph = phi(used, mission.budget.t_b, mission.budget.t_plan, mission.budget.eta)
    return Plan(path, np.zeros(used, dtype=np.int8), risk, ph, ph * risk)


def solve_full(mission: Mission, knowledge: Knowledge, position, elapsed: int,
               with_camera: bool, incurred: float = 0.0) -> Plan | Infeasible:
    """Full-horizon (8) (or (4) without camera changes) from ``position`` to the goal.

    ``incurred``: risk already flown (see :func:`planner.exact.solve`)."""
    w = full_window(mission.budget, elapsed)
    if with_camera:
        cost, modes = knowledge.cost_best()
        return solve(cost, tuple(position), mission.world.goal, w, modes, incurred)
    return solve(knowledge.cost_nominal(), tuple(position), mission.world.goal, w, None, incurred)


def _path_cost(cost: np.ndarray, path: np.ndarray) -> float:
    """The summed cost of the cells a path enters (its PR on that map)."""
    return float(np.sum(cost[path[1:, 0], path[1:, 1], path[1:, 2]]))


def _runs(flags: np.ndarray, begin: int) -> tuple[int, int] | None:
    """First maximal run [a, b] of True in flags[begin:], or None."""
    idx = np.flatnonzero(flags[begin:])
    if len(idx) == 0:
        return None
    a = begin + int(idx[0])
    rest = np.flatnonzero(~flags[a:])
    b = (a + int(rest[0]) - 1) if len(rest) else len(flags) - 1
    return a, b


class _Base:
    name = "base"

    def __init__(self) -> None:
        self.mission: Mission | None = None

    def start(self, mission: Mission, knowledge: Knowledge) -> Trajectory | Infeasible:
        self.mission = mission
        ref = reference_plan(mission, knowledge)
        if isinstance(ref, Infeasible):
            return ref
        return Trajectory.from_plan(ref, mission.camera.nominal)

    def _abort_or_full(self, t: int, traj: Trajectory, knowledge: Knowledge,
                       info: dict) -> Trajectory | None:
        """Full-horizon (8) from the current cell: the last resort when a kept trajectory is unsafe."""
        assert self.mission is not None
        plan = solve_full(self.mission, knowledge, traj.cells[0], t, with_camera=len(self.mission.camera.allowed) > 1)
        info["full_replan"] = True
        if isinstance(plan, Infeasible):
            info["aborted"] = True
            info["detail"] = str(plan)
            return None
        return Trajectory.from_plan(plan, int(traj.modes[0]))


class SCMP(_Base):
    """Algorithm 1. ``phase2=False`` gives the PP baseline (camera nominal, no (8)).

    ``choices`` (:class:`planner.choices.Choices`; default the paper's) switches the replanning
    choices of the authors' code one by one: ``trigger``, ``segment_map``, ``late_detour`` and
    ``failed_segment`` (their meaning is in ``planner.choices``)."""

    name = "SC-MP"

    def __init__(self, phase2: bool = True, choices: Choices | None = None):
        super().__init__()
        self.phase2 = phase2
        if not phase2:
            self.name = "PP"
        self.choices = choices or Choices()
        self._memo: dict = {}
        self._memo_version = (None, -1)
        self._true: tuple | None = None

    def start(self, mission: Mission, knowledge: Knowledge) -> Trajectory | Infeasible:
        self._true = None
        if self.choices.segment_map == "true":  # the oracle: every region of the true world
            full = RiskMap(knowledge.world, mission.camera, np.ones(knowledge.world.n_regions, dtype=bool))
            best, modes = full.best_allowed()
            self._true = (np.where(knowledge.obstacles, np.inf, full.nominal),
                          (np.where(knowledge.obstacles, np.inf, best), modes))
        return super().start(mission, knowledge)

    def _costs(self, knowledge: Knowledge, which: int):
        """The cost of segment problem (7) (an array) or (8) (cost, modes): on the known map, or
        on the true one under ``segment_map=true``."""
        if self._true is not None:
            return self._true[0] if which == 7 else self._true[1]
        return knowledge.cost_nominal() if which == 7 else knowledge.cost_best()

    def _solve(self, knowledge: Knowledge, which: int, pi, pj, w: Window) -> Plan | Infeasible:
        """(7) (``which`` = 7) or (8) on a segment, memoised while the knowledge is unchanged.

        Moving one step along an unchanged trajectory leaves tau_{s,i} and tau_{j,e} as they
        were, so the same segment problems recur step after step (a segment solved by (8) stays
        risky and is in U again); their solutions are a pure function of the key below.
        """
        version = (id(knowledge), knowledge.risk.version)
        if version != self._memo_version:
            self._memo.clear()
            self._memo_version = version
        key = (which, pi, pj, w)
        res = self._memo.get(key)
        if res is None:
            if which == 7:
                res = solve(self._costs(knowledge, 7), pi, pj, w)
            else:
                cost8, mode8 = self._costs(knowledge, 8)
                res = solve(cost8, pi, pj, w, mode8)
            self._memo[key] = res
        return res

    def step(self, t: int, traj: Trajectory, knowledge: Knowledge) -> tuple[Trajectory, StepInfo]:
        assert self.mission is not None, "start() first"
        m = self.mission
        ch = self.choices
        nominal = m.camera.nominal
        cost7 = knowledge.cost_nominal()
        cells = traj.cells
        c7 = cost7[cells[:, 0], cells[:, 1], cells[:, 2]]
        flags = c7 > 0
        flags[0] = False  # the current position is never replanned
        if ch.trigger == "next":
            # the code's trigger: a region in view and the next cell risky (a forbidden next
            # cell always triggers); the camera plan of the cells not replanned is kept
            modes = traj.modes.copy()
            fire = len(cells) > 1 and bool(flags[1]) and (len(knowledge.in_view) > 0 or not np.isfinite(c7[1]))
            if not fire:
                return traj, StepInfo()
            flags[1:] = np.cumprod(flags[1:]).astype(bool)  # the first risky run only
        else:
            modes = np.full(len(cells), nominal, dtype=np.int8)  # line 1: omega_t = omega_t^0
            modes[0] = traj.modes[0]
        info = dict(segments=0, solved_by_7=0, solved_by_8=0, kept=0)
        unsafe = False
        scan = 1
        pieces_cells = []
        pieces_modes = []
        last = 0  # cells[last] is the first not yet emitted
        while True:
            run = _runs(flags, scan)
            if run is None:
                break
            a, b = run
            i = a - 1
            n = len(cells) - 1
            j = b + 1 if b < n else n
            info["segments"] += 1
            # Time already used before p_i (emitted cells count) and left after p_j.
            emitted = sum(len(p) for p in pieces_cells) + (i - last)
            tau_si = t + emitted
            tau_je = n - j
            w = Window(m.budget.t_b - tau_si - tau_je, m.budget.t_plan - tau_si - tau_je, m.budget.eta,
                       m.budget.objective)
            pi, pj = tuple(int(v) for v in cells[i]), tuple(int(v) for v in cells[j])
            r7 = self._solve(knowledge, 7, pi, pj, w)
            new_cells = new_modes = None
            # a (7) detour with no known risk is taken (known: under segment_map=true it was
            # searched on the true map, but accepted on what the UAV knows, as in the code);
            # late_detour=camera: only if it is not late either
            free7 = (isinstance(r7, Plan)
                     and (r7.risk if self._true is None else _path_cost(cost7, r7.path)) == 0.0
                     and (ch.late_detour == "accept" or r7.steps <= w.t_opt + 1e-9))
            if free7:
                new_cells, new_modes = r7.path, r7.modes
                info["solved_by_7"] += 1
            elif self.phase2:
                r8 = self._solve(knowledge, 8, pi, pj, w)
                if isinstance(r8, Plan):
                    new_cells, new_modes = r8.path, r8.modes
                    info["solved_by_8"] += 1
            elif isinstance(r7, Plan):
                new_cells, new_modes = r7.path, r7.modes  # PP keeps the least-risk nominal path
                info["solved_by_7"] += 1
            if new_cells is None:
                info["kept"] += 1
                if ch.failed_segment == "skip" and not self.phase2:
                    # the code deletes the segment: p_i is followed by p_j, one (non-adjacent) move
                    new_cells = cells[[i, j]]
                    new_modes = modes[[j]]
                else:
                    new_cells = cells[i:j + 1]
                    seg = new_cells[1:]
                    if self.phase2:
                        _, mode8 = knowledge.cost_best()
                        new_modes = mode8[seg[:, 0], seg[:, 1], seg[:, 2]]
                    else:
                        new_modes = np.full(len(seg), nominal, dtype=np.int8)
                    if not np.all(np.isfinite(c7[i + 1:j + 1])):
                        unsafe = True
            # Emit cells[last..i-1], then the new segment p_i..p_{j-1} (p_j starts what follows).
            pieces_cells.append(cells[last:i])
            pieces_modes.append(modes[last:i])
            pieces_cells.append(new_cells[:-1])
            pieces_modes.append(np.concatenate([[modes[i]], new_modes[:-1]]).astype(np.int8))
            last = j
            modes[j] = new_modes[-1] if len(new_modes) else modes[j]
            if j == n:
                break
            scan = j + 1
        pieces_cells.append(cells[last:])
        pieces_modes.append(modes[last:])
        new_traj = Trajectory(np.concatenate(pieces_cells).astype(np.int64),
                              np.concatenate(pieces_modes).astype(np.int8))
        if unsafe:
            fixed = self._abort_or_full(t, traj, knowledge, info)
            new_traj = fixed if fixed is not None else new_traj
        return new_traj, StepInfo(**info)


class PP(SCMP):
    """Path planning only: Algorithm 1's segment replanning by (7), camera nominal, no phase 2."""

    def __init__(self, choices: Choices | None = None) -> None:
        super().__init__(phase2=False, choices=choices)


class SC(_Base):
    """Sensor configuration only: the reference waypoints, privacy mode wherever known risk > 0."""

    name = "SC"

    def step(self, t: int, traj: Trajectory, knowledge: Knowledge) -> tuple[Trajectory, StepInfo]:
        assert self.mission is not None, "start() first"
        cam = self.mission.camera
        cells = traj.cells
        c7 = knowledge.cost_nominal()[cells[:, 0], cells[:, 1], cells[:, 2]]
        modes = np.where(c7 > 0, cam.privacy, cam.nominal).astype(np.int8)
        modes[0] = traj.modes[0]
        info: dict = {}
        if not np.all(np.isfinite(c7[1:])):
            info["aborted"] = True
            info["detail"] = "the reference trajectory enters a forbidden cell and SC does not replan"
        return Trajectory(cells, modes), StepInfo(**info)


class Exact(_Base):
    """Full-horizon exact re-solve every step: of (8) (``camera=True``) or of (4).

    Unlike the paper's per-step problems, it minimises the whole flight's objective
    phi(tau_total) * (risk flown so far + risk ahead), the risk flown so far re-evaluated on
    the current knowledge: with full prior knowledge it then keeps its t = 0 optimum, so it is an
    upper reference for every method (eq 4 alone would trade a risk already taken for a longer,
    risk-free tail whose penalty multiplies that risk).
    """

    def __init__(self, camera: bool = True):
        super().__init__()
        self.camera = camera
        self.name = "EXACT" if camera else "EXACT-NOCAM"
        self._flown: list[tuple[int, int, int, int]] = []

    def start(self, mission: Mission, knowledge: Knowledge) -> Trajectory | Infeasible:
        self._flown = []
        return super().start(mission, knowledge)

    def step(self, t: int, traj: Trajectory, knowledge: Knowledge) -> tuple[Trajectory, StepInfo]:
        assert self.mission is not None, "start() first"
        if t > 0:
            c = traj.cells[0]
            self._flown.append((int(traj.modes[0]), int(c[0]), int(c[1]), int(c[2])))
        incurred = 0.0
        if self._flown:
            f = np.array(self._flown)
            incurred = float(np.sum(knowledge.risk.fields[f[:, 0], f[:, 1], f[:, 2], f[:, 3]]))
        plan = solve_full(self.mission, knowledge, traj.cells[0], t, self.camera, incurred)
        if isinstance(plan, Infeasible):
            return traj, StepInfo(aborted=True, detail=str(plan))
        return Trajectory.from_plan(plan, int(traj.modes[0])), StepInfo(full_replan=True)


@dataclass(frozen=True)
class PlannerTraits:
    """What a planner does, as data for the layers above (the mission loop's phase labels, the
    tables, the help texts): ``replans_path``: it may change where the UAV flies (False: SC,
    which only switches the camera on the reference waypoints); ``reconfigures_camera``: it may
    fly a non-nominal camera mode; ``takes_choices``: it applies the replanning choices of
    :mod:`planner.choices` (``trigger``, ``segment_map``, ...)."""

    replans_path: bool
    reconfigures_camera: bool
    takes_choices: bool = False


#: The planners: factory(choices: Choices | None) -> OnlinePlanner.
PLANNERS: Registry[PlannerTraits] = Registry("planner", PlannerInputError, capabilities=PlannerTraits)
PLANNERS.register("SC-MP", lambda choices=None: SCMP(choices=choices),
                  "Algorithm 1: replan risky segments by (7), else reconfigure the camera by (8)",
                  aliases=("scmp",), capabilities=PlannerTraits(True, True, True))
PLANNERS.register("PP", lambda choices=None: PP(choices=choices),
                  "path planning only: risky segments replanned by (7), camera nominal",
                  capabilities=PlannerTraits(True, False, True))
PLANNERS.register("SC", lambda choices=None: SC(),
                  "sensor configuration only: the reference path, privacy mode wherever known risk > 0",
                  capabilities=PlannerTraits(False, True))
PLANNERS.register("EXACT", lambda choices=None: Exact(camera=True),
                  "full-horizon exact re-solve of (8) every step (an upper reference)",
                  capabilities=PlannerTraits(True, True))
PLANNERS.register("EXACT-NOCAM", lambda choices=None: Exact(camera=False),
                  "full-horizon exact re-solve of (4) every step, camera nominal",
                  capabilities=PlannerTraits(True, False))


def make_planner(name: str, choices: Choices | None = None) -> OnlinePlanner:
    """A new planner by name or alias (:data:`PLANNERS`); ``choices``: the replanning choices
    (``planner.choices``) for the planners that take them. An unknown name is a one-line
    PlannerInputError listing the registered ones."""
    return PLANNERS.create(name, choices)
