"""The mission loop: fly a planner's trajectory with a :class:`~scmp_sim.vehicle.Vehicle`,
sensing with a :class:`perception.api.Perception`, publishing every step on an
:class:`~scmp_sim.mission.events.EventBus`.

It talks to nothing else: no PyBullet, no simulator internals, so the same loop flies over
MAVLink. At every planning step (the vehicle arrives at a grid cell):

1. capture a camera frame and pass it to perception (``observe(frame) -> [RegionUpdate]``);
   a vehicle without camera images (``has_camera`` False: a MAVLink aircraft flown without a
   video stream) gives a *pose-only* frame instead (``pose_frame()``: the camera's pose from
   telemetry, ``rgb`` None), which serves a perception that reads only the pose (the oracle,
   ``needs_images`` False); a perception that needs images on such a vehicle is refused before
   anything flies (:func:`check_sensing`, a one-line MissionError);
   with an exposure meter (``run_mission(meter=...)``, built by :mod:`scmp_sim.assembly` from
   the world's private areas and physical camera modes), a frame with pixels and depth is also
   measured, in the camera mode it was taken in (the flown mode at the gimbal's pitch; nominal
   with the camera decoupled), and published as :class:`FrameExposed` after its
   :class:`FrameCaptured` (``summary['frames_measured']``, ``measure_time_mean_s``);
2. turn the region updates into the planner's knowledge (:class:`Belief`, below);
3. run the planner's ``step`` (planner/online.py: SC-MP, PP, SC, EXACT, EXACT-NOCAM);
4. command the camera mode of the next cell and fly to it.

**Knowledge.** Obstacles come from the map, as in the paper (every building is in O before
flight, planner/generate.py); only which buildings are *private*, and how, is learned. A share ER
of the true private regions is known before flight (``planner.generate.prior_mask``, drawn with
the run's seed; the default ER is the world's own), the reference path is problem (4) on that
prior. A private ``RegionUpdate`` marks the map's building cells it covers (a region is one grid
cell, planner/model.py); a detection whose cells hold no building is snapped to the nearest
building cell of its layer within one cell, else dropped (counted in ``MapUpdate.dropped``): a
private region always lies inside a building, so a mislocalised box never makes a free cell
forbidden. A detected cell that is a true region of the detected class makes that region known;
any other (a house seen as an apartment, a shop seen as a house) becomes an *extra* region of the
planner's belief, with the detected class (``MapUpdate.extra_regions``): the planner avoids what
it believes, the metrics count what is true. Obstacle-kind detections are logged only.

**Flying.** The paper moves one cell per step at a constant speed v. Stopping at every cell
centre would add a brake-and-accelerate (~3 s at 5 m/s) to every step, so the loop flies
*straight runs*: the vehicle is sent to the far end of the run of equal moves that starts at the
current cell (``goto`` to that cell's centre, at the cruise speed), and the planning step for an
intermediate cell happens as the vehicle passes it (its along-track distance to the cell centre
below ``pass_lead_m``), without slowing down. A turn, a replan or the goal ends the run: the
vehicle brakes into that cell (within ``corner_tolerance_m``, ``goal_tolerance_m`` at the goal).
Time check: the flight from the start cell (after take-off) to the goal should take at most
``T_plan * cell / v`` plus an allowance of ``turn_allowance_s`` per change of direction (one
brake and re-acceleration, measured at ~1.0 s at 5 m/s over 10 m cells; vertical moves are also
limited to 5 m/s up, 4 m/s down) and ``fixed_allowance_s``; ``summary['within_budget']`` says
whether it did.

**Camera.** The next cell's camera mode (planner index -> name -> ``set_camera_mode``, names as in
assets/m100/params.toml [camera_modes]) is commanded as the vehicle leaves a cell; the gimbal
turns at 120 deg/s, so the 120 deg from nominal (-90) to privacy (+30) take ~1 s: about when the
vehicle crosses into the next cell at 5 m/s. The mode counted as *flown* in a cell is the one
whose gimbal pitch is nearest the measured pitch on arrival; modes tied at that pitch (nominal
and reduced are both nadir, differing only in resolution) go to the commanded mode, then the
mode flown into the previous cell, then the first (:func:`flown_mode`). Camera modes are physical: in
privacy mode the camera looks up and perception sees little. ``couple_camera=False`` leaves the
gimbal nominal (perception always sees through the nominal camera) while the risk is still
counted with the planned mode: the grid model's assumption, for measuring the coupling.

**Risk.** Each flown cell adds eq (2) over the *true* regions with the flown mode
(``planner.risk.true_fields``, the planner's own field), as planner/episode.py counts it; the
intrusion and exposure rates are episode.py's (share of flown steps inside some true r_high
sphere; ... with the camera nominal), so grid and SIL metrics compare directly.

**Statuses** (``RunEnded.status``): ``goal``; ``collision`` (a vehicle crash event, or a cell of a
true obstacle / r_low zone entered); ``timeout`` (more planning steps than the cap, or a move
that did not arrive in time); ``infeasible`` (no reference path: the vehicle never takes off; or
the planner aborted: it holds position and lands, retracing flown cells back to one whose
column down to the ground is free rather than flying blind); ``error`` (anything else, one line);
``aborted`` (interrupted).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict
from typing import NamedTuple

import numpy as np

from planner.episode import GroundTruth
from planner.exact import Infeasible
from planner.generate import prior_mask
from planner.model import GridWorld, PlannerInputError
from planner.online import PLANNERS, OnlinePlanner, StepInfo, Trajectory, make_planner
from planner.risk import CellContributions

from perception.types import needs_images

from scmp_sim.mission.events import (
    BuildingInfo,
    CameraModeChanged,
    EventBus,
    FrameCaptured,
    FrameExposed,
    MapUpdate,
    PlanChanged,
    PoseSample,
    RegionInfo,
    RunEnded,
    RunStarted,
    StepArrived,
    VehicleNote,
)
from scmp_sim.mission.belief import Belief
from scmp_sim.mission.config import MissionConfig, MissionError, MissionResult, planner_name
from scmp_sim.vehicle import VehicleError, has_camera
from scmp_sim.vehicle.camera_modes import mode_pitches_rad

# ----------------------------------------------------------------------------------- helpers


def _phase_of(planner: str, info: StepInfo, first: bool = False) -> str:
    """The PlanChanged phase of a step's new plan (scmp_sim.mission.events.PlanChanged): a
    planner that never replans the path (``PlannerTraits.replans_path`` False: SC) changes only
    the camera ('sc')."""
    if first:
        return "reference"
    if info.aborted:
        return "abort"
    if not PLANNERS.capabilities(planner).replans_path:
        return "sc"
    if info.full_replan:
        return "full"
    if info.solved_by_8:
        return "phase2"
    if info.solved_by_7:
        return "phase1"
    return "phase2" if info.kept else "phase1"


def _cell(c) -> tuple[int, int, int]:
    return (int(c[0]), int(c[1]), int(c[2]))


def _straight_run_end(cells: np.ndarray) -> int:
    """Index of the far end of the run of equal moves that starts at ``cells[0]`` (>= 1)."""
    d = cells[1] - cells[0]
    k = 1
    while k + 1 < len(cells) and np.array_equal(cells[k + 1] - cells[k], d):
        k += 1
    return k


def flown_mode(pitch: float, mode_pitch: np.ndarray, commanded: int, last: int) -> int:
    """The planner mode index flown at gimbal pitch ``pitch`` (rad): the mode whose pitch
    (``mode_pitch``, rad per mode) is nearest. Modes may share a pitch (nominal and reduced are
    both nadir; they differ in resolution, which no pitch shows), so among the modes tied at the
    nearest pitch (within 1e-6 rad) the commanded mode wins, then ``last`` (the mode flown into
    the previous cell), then the first of them."""
    d = np.abs(np.asarray(mode_pitch, dtype=np.float64) - float(pitch))
    tied = [int(k) for k in np.flatnonzero(d <= float(d.min()) + 1e-6)]
    for k in (int(commanded), int(last)):
        if k in tied:
            return k
    return tied[0]


def check_sensing(perception, camera: bool, perception_name: str = "") -> None:
    """A one-line :class:`MissionError` where ``perception`` needs images
    (``perception.types.needs_images``) and the vehicle has no camera (``camera`` False:
    ``scmp_sim.vehicle.has_camera``). The loop checks it before anything flies;
    :mod:`scmp_sim.assembly` before it opens a vehicle."""
    if not camera and needs_images(perception):
        name = perception_name or type(perception).__name__
        raise MissionError(f"perception {name} needs camera images and the vehicle has no video source: give one "
                           "(--video URL with --link mavlink) or use --perception oracle, which needs only the pose")


class _Ending(NamedTuple):
    """How a flight ended: a :data:`~scmp_sim.mission.config.STATUSES` status and its one-line detail."""

    status: str
    detail: str


class _Run:
    """One mission's state (run_mission's body, split up for readability)."""

    def __init__(self, scenario, vehicle, perception, planner: str, bus: EventBus, seed: int,
                 exploration_rate: float | None, cfg: MissionConfig, perception_name: str, world_name: str,
                 meter=None):
        self.images = has_camera(vehicle)     # False: pose-only frames (vehicle.pose_frame())
        check_sensing(perception, self.images, perception_name)
        if not self.images and not callable(getattr(vehicle, "pose_frame", None)):
            raise MissionError(f"{type(vehicle).__name__} has no camera images and no pose_frame(): "
                               "nothing to sense from")
        self.sc = scenario
        self.v = vehicle
        self.per = perception
        self.meter = meter                    # None: frames are not measured (no FrameExposed)
        self.measure_times: list[float] = []  # wall s per measured frame
        self.bus = bus
        self.cfg = cfg
        self.seed = int(seed)
        self.mission = scenario.mission
        self.world: GridWorld = self.mission.world
        self.cam = self.mission.camera
        self.planner_name = planner_name(planner)
        self.perception_name = perception_name
        self.world_name = world_name or scenario.name
        self.mode_names = tuple(m.name for m in self.cam.modes)
        self.nominal = self.cam.nominal
        n = self.world.n_regions
        if exploration_rate is None:
            er = float(scenario.prior.sum()) / n if n else 0.0
        else:
            er = float(exploration_rate)
            if not (0.0 <= er <= 1.0):
                raise MissionError(f"exploration rate must be in [0, 1], got {er}")
        self.er = er
        self.prior = prior_mask(np.random.default_rng(self.seed), n, er) if n else np.zeros(0, dtype=bool)
        self.truth = GroundTruth(self.mission)
        self._contrib = None   # planner.risk.CellContributions, built on the first arrival of a stencil world
        self.belief = Belief(self.world, self.cam, self.prior)
        self.cs = float(scenario.cell_size)
        self.speed = float(scenario.cruise_speed)
        if scenario.grid is not None:
            self.origin = np.array([*scenario.grid.spec.origin, 0.0])
        else:
            self.origin = np.zeros(3)
        self.mode_pitch = np.array(mode_pitches_rad(self.mode_names))   # CameraModeError names a missing mode
        self.risk_total = 0.0
        self.mode_cmd = self.nominal
        self.phase = "reference"
        self.labels: list[str] = []
        self.n_events = 0
        self.t0 = 0.0
        self.frames = 0
        self.detections = 0
        self.turns = 0
        self.replans = 0
        self.attempts = 0
        self.mode_changes = 0
        self.plan_times: list[float] = []
        self.flown_cells: list[tuple[int, int, int]] = [_cell(self.world.start)]
        self.flown_modes: list[int] = [self.nominal]
        self.arrive_t: list[float] = []
        self.step_started = math.nan
        self.heading: tuple[int, int, int] | None = None   # the last move (cells), for counting turns
        self.extra_regions = 0
        self.dropped = 0

    # --- geometry, time, events -------------------------------------------------------------
    def centre(self, c) -> np.ndarray:
        c = np.asarray(c, dtype=np.float64)
        return self.origin + (c + 0.5) * self.cs

    def now(self) -> float:
        return float(self.v.state().t) - self.t0

    def publish(self, ev) -> None:
        self.bus.publish(ev)

    def vehicle_notes(self) -> bool:
        """Publish new vehicle events; True if one was a crash."""
        evs = self.v.events()
        crashed = False
        for e in evs[self.n_events:]:
            self.publish(VehicleNote(float(e.t) - self.t0, e.kind, e.detail, np.asarray(e.position, dtype=float)))
            crashed |= e.kind == "crash"
        self.n_events = len(evs)
        return crashed

    def on_pose(self, st) -> None:
        self.publish(PoseSample(float(st.t) - self.t0, st.position, st.velocity, st.attitude, float(st.gimbal_pitch),
                                float(st.gimbal_yaw), self.mode_names[self.mode_cmd], self.risk_total, self.phase))

    # --- the run start ----------------------------------------------------------------------
    def run_started(self, reference: np.ndarray) -> None:
        w = self.world
        buildings = []
        city = self.sc.city
        if city is not None:
            for i, b in enumerate(city.buildings):
                try:
                    fp = np.asarray(b.footprint.exterior.coords, dtype=float)[:, :2]
                except AttributeError:  # a multipolygon: its largest part
                    g = max(b.footprint.geoms, key=lambda g: g.area)
                    fp = np.asarray(g.exterior.coords, dtype=float)[:, :2]
                buildings.append(BuildingInfo(i, b.cls.value, fp, float(b.base), float(b.base + b.height)))
        regions = []
        for i, (c, k) in enumerate(zip(w.region_centres, w.region_classes)):
            rc = w.risk_classes[int(k)]
            regions.append(RegionInfo(i, rc.name, _cell(c), self.centre(c), rc.r_low * self.cs, rc.r_high * self.cs,
                                      bool(self.prior[i]), float(rc.h)))
        self.publish(RunStarted(
            0.0, self.world_name, self.planner_name, self.perception_name, self.seed, tuple(w.shape), self.cs,
            self.origin.copy(), _cell(w.start), _cell(w.goal), int(math.floor(self.mission.budget.t_plan + 1e-9)),
            self.speed, self.mode_names, reference, tuple(buildings), tuple(regions), tuple(float(x) for x in self.cam.ws),
            self.cs / self.speed, {**asdict(self.cfg), "exploration_rate": self.er,
                                   "prior_known": int(self.prior.sum()), "t_b": self.mission.budget.t_b,
                                   "t_plan": self.mission.budget.t_plan, "view_radius": self.sc.view_radius},
            risk_model=str(getattr(self.sc, "risk_model", "") or "")))

    # --- plan bookkeeping -------------------------------------------------------------------
    def plan_changed(self, step: int, new: Trajectory, old: Trajectory | None, phase: str, detail: str = "") -> None:
        labels = []
        for k in range(len(new.cells)):
            same = (old is not None and k < len(old.cells) and np.array_equal(old.cells[k], new.cells[k])
                    and old.modes[k] == new.modes[k] and k < len(self.labels))
            if same:
                labels.append(self.labels[k])
            elif new.modes[k] != self.nominal and phase in ("phase1", "phase2"):
                labels.append("phase2")
            else:
                labels.append(phase)
        self.labels = labels
        self.publish(PlanChanged(self.now(), step, phase, new.cells.copy(), new.modes.copy(), detail))

    def set_mode(self, step: int, mode: int) -> None:
        if mode == self.mode_cmd:
            return
        prev = self.mode_names[self.mode_cmd]
        self.mode_cmd = int(mode)
        self.mode_changes += 1
        if self.cfg.couple_camera:
            self.v.set_camera_mode(self.mode_names[self.mode_cmd])
        self.publish(CameraModeChanged(self.now(), step, self.mode_names[self.mode_cmd], prev))

    def flown_mode(self, pitch: float) -> int:
        """The mode counted as flown at gimbal pitch ``pitch`` (:func:`flown_mode`); the
        commanded one when the camera is decoupled (risk counted with the planned mode)."""
        if not self.cfg.couple_camera:
            return self.mode_cmd
        return flown_mode(pitch, self.mode_pitch, self.mode_cmd, self.flown_modes[-1])

    def camera_mode_now(self) -> int:
        """The mode the camera physically has now, for measuring a frame's exposure: the flown
        mode at the measured gimbal pitch; nominal when the camera is decoupled (the gimbal and
        the camera's settings stay nominal whatever the planner chose)."""
        if not self.cfg.couple_camera:
            return self.nominal
        return self.flown_mode(self.v.state().gimbal_pitch)

    # --- flying -----------------------------------------------------------------------------
    def fly_move(self, cells: np.ndarray) -> tuple[str, str]:
        """Fly from cells[0] to cells[1] along the straight run that starts there.

        Returns ('ok' | 'collision' | 'timeout', detail)."""
        cur, nxt = cells[0], cells[1]
        k = _straight_run_end(cells)
        target = self.centre(cells[k])
        c_cur, c_nxt = self.centre(cur), self.centre(nxt)
        u = (c_nxt - c_cur) / self.cs
        end = k == 1
        goal = _cell(nxt) == _cell(self.world.goal)
        tol = self.cfg.goal_tolerance_m if goal else self.cfg.corner_tolerance_m
        deadline = self.v.state().t + self.cfg.move_timeout_s
        while True:
            st = self.v.state()
            pos = np.asarray(st.position, dtype=float)
            if end:
                dist = float(np.linalg.norm(pos - c_nxt))
                if dist <= tol:
                    return "ok", ""
            else:
                along = float(np.dot(c_nxt - pos, u))
                cross = float(np.linalg.norm((c_nxt - pos) - along * u))
                dist = along
                if along <= self.cfg.pass_lead_m and cross < self.cs / 2:
                    return "ok", ""
            if st.crashed:
                return "collision", ""
            if st.t > deadline:
                return "timeout", (f"no arrival at cell {_cell(nxt)} within {self.cfg.move_timeout_s:g} s "
                                   f"({dist:.1f} m to go)")
            wait = max(0.05, abs(dist) / self.speed - 0.1)
            try:
                self.v.goto(target, speed_m_s=self.speed, tolerance_m=tol if end else 0.3, timeout_s=wait)
            except VehicleError as e:
                if self.v.state().crashed:
                    return "collision", str(e)
                raise
            if self.vehicle_notes():
                return "collision", ""

    def safe_land(self, step: int) -> str:
        """Hold, then land where the column below is free, retracing flown cells if needed.

        From the abort on, the pose samples' phase is ``hold``. Flying back is part of the
        flight: in each cell flown back over the camera takes the least risky allowed mode on
        what is known now (``Knowledge.cost_best``: privacy where a known region's risk reaches
        the cell), each cell re-entered is a flown step (StepArrived, its true risk added to PR),
        and the descent is flown in the mode with the least known risk over the column."""
        self.phase = "hold"
        _, best = self.belief.knowledge.cost_best()
        path = list(reversed(self.flown_cells))
        try:
            here = self.flown_cells[-1]
            self.v.goto(self.centre(here), speed_m_s=self.speed, tolerance_m=0.5, timeout_s=5.0)
            for i, c in enumerate(path):
                if self.column_free(c):
                    # back along cells already flown: known to be free
                    for b in path[1:i + 1]:
                        mode = int(best[b])
                        self.set_mode(step, mode)
                        self.v.goto(self.centre(b), speed_m_s=self.speed, tolerance_m=1.0,
                                    timeout_s=self.cfg.move_timeout_s)
                        step += 1
                        self.arrive(step, Trajectory(np.array([self.flown_cells[-1], b], dtype=np.int64),
                                                     np.array([self.mode_cmd, mode], dtype=np.int8)))
                    self.set_mode(step, self.descent_mode(c))
                    ok = self.v.land(timeout_s=max(60.0, 3.0 * self.centre(c)[2] / 0.7))
                    self.vehicle_notes()
                    return f"landed at cell {c}" if ok else f"landing at cell {c} did not finish"
            return "holding: no flown cell has a free column to land in"
        except VehicleError as e:
            self.vehicle_notes()
            return f"landing failed: {e}"

    def descent_mode(self, c) -> int:
        """The allowed camera mode with the least known risk summed over cell ``c`` and the column
        below it (ties: nominal first), for the landing descent."""
        allowed = list(self.cam.allowed)
        order = [self.nominal] + [k for k in allowed if k != self.nominal]
        col = self.belief.knowledge.risk.fields[order, c[0], c[1], :c[2] + 1].sum(axis=1)
        return int(order[int(np.argmin(col))])

    # --- the loop ---------------------------------------------------------------------------
    def run(self) -> MissionResult:
        """The mission: reference plan, take-off, planning steps to the goal, the ending."""
        wall0 = time.perf_counter()
        self.t0 = float(self.v.state().t)
        planner = make_planner(self.planner_name)
        ref = planner.start(self.mission, self.belief.knowledge)
        if isinstance(ref, Infeasible):
            self.run_started(np.zeros((0, 3), dtype=np.int64))
            return self.finish("infeasible", f"no reference path: {ref}", np.zeros((0, 3), dtype=np.int64), wall0)
        reference = self.publish_reference(ref)
        start = _cell(self.world.start)
        if not self.column_free(start):
            return self.finish("error", f"the start cell {start} has a building below it: the vehicle cannot take "
                                        "off there", reference, wall0)
        self.v.add_listener(self.on_pose, self.cfg.pose_hz)
        try:
            failed = self.take_off(start)
            if failed is not None:
                return self.finish(*failed, reference, wall0)
            status, detail = self.fly_to_goal(planner, ref)
            if status == "goal":
                self.land_at_goal()
        except KeyboardInterrupt:
            self.finish("aborted", "interrupted", reference, wall0)
            raise
        except VehicleError as e:
            status, detail = self.vehicle_failure(e)
        except (PlannerInputError, MissionError) as e:
            status, detail = "error", str(e)
        finally:
            self.stop_pose_samples()
        return self.finish(status, detail, reference, wall0)

    def publish_reference(self, ref: Trajectory) -> np.ndarray:
        """Announce the run and its reference plan (problem (4) on the prior); returns the reference cells."""
        reference = ref.cells.copy()
        self.run_started(reference)
        self.labels = ["reference"] * len(ref.cells)
        self.plan_changed(0, ref, None, "reference")
        return reference

    def column_free(self, c) -> bool:
        """No building below cell ``c``: the vehicle can take off or land straight down there."""
        return not self.world.obstacles[c[0], c[1], :c[2]].any()

    def take_off(self, start: tuple[int, int, int]) -> _Ending | None:
        """Nominal camera, arm, climb to the start cell's centre; the ending if that failed."""
        # the gimbal starts wherever it was (SimVehicle: level): point it nominal first
        self.v.set_camera_mode(self.mode_names[self.nominal])
        self.v.arm()
        c0 = self.centre(start)
        ok = self.v.takeoff(float(c0[2]), timeout_s=self.cfg.takeoff_timeout_s)
        ok = ok and self.v.goto(c0, speed_m_s=self.speed, tolerance_m=0.3, timeout_s=self.cfg.takeoff_timeout_s)
        if self.vehicle_notes() or self.v.state().crashed:
            return _Ending("collision", "crashed on take-off")
        if not ok:
            return _Ending("timeout", f"take-off to {c0[2]:.1f} m did not finish")
        return None

    def fly_to_goal(self, planner: OnlinePlanner, traj: Trajectory) -> _Ending:
        """Planning steps from the start cell (in the air) until the goal or another ending."""
        self.step_started = self.now()
        cap = self.cfg.max_steps if self.cfg.max_steps is not None else int(4 * self.mission.budget.t_plan) + 10
        goal = _cell(self.world.goal)
        pos = _cell(self.world.start)
        step = 0
        while pos != goal:
            if step >= cap:
                return _Ending("timeout", f"not at the goal after {cap} steps")
            self.sense(step)
            new_traj, info = self.plan_step(planner, step, traj)
            ended = self.adopt_plan(step, traj, new_traj, info)
            if ended is not None:
                return ended
            self.leave_cell(step, new_traj)
            ended = self.fly_next(new_traj)
            if ended is not None:
                return ended
            step += 1
            pos = self.arrive(step, new_traj)
            traj = Trajectory(new_traj.cells[1:], new_traj.modes[1:])
            self.labels = self.labels[1:]
            if self.truth.forbidden[pos]:
                return _Ending("collision", f"entered forbidden cell {pos} at step {step}")
        return _Ending("goal", "")

    def sense(self, step: int) -> None:
        """Capture a frame (a pose-only one from a vehicle without camera images), pass it to
        perception and fold its region updates into the belief."""
        frame = self.v.capture() if self.images else self.v.pose_frame()
        updates = list(self.per.observe(frame))
        self.frames += 1
        dets = tuple(getattr(self.per, "last_detections", ()) or ())
        self.detections += len(dets)
        self.publish(FrameCaptured(self.now(), step, frame, dets))
        self.measure(step, frame)
        if updates:
            new, extras, dropped, obst = self.belief.apply(updates)
            self.extra_regions += len(extras)
            self.dropped += dropped
            self.publish(MapUpdate(self.now(), step, tuple(updates), tuple(new), tuple(obst),
                                   tuple(extras), dropped))

    def measure(self, step: int, frame) -> None:
        """Publish the frame's measured privacy exposure (:class:`FrameExposed`) when the run has
        an exposure meter and the frame has pixels and depth (not a pose-only frame, not a
        real camera's image without depth), with the camera mode it was taken in."""
        if self.meter is None or getattr(frame, "rgb", None) is None or getattr(frame, "depth", None) is None:
            return
        t0 = time.perf_counter()
        exposure = self.meter.measure(frame, self.mode_names[self.camera_mode_now()])
        self.measure_times.append(time.perf_counter() - t0)
        self.publish(FrameExposed(self.now(), step, exposure))

    def plan_step(self, planner: OnlinePlanner, step: int, traj: Trajectory) -> tuple[Trajectory, StepInfo]:
        """The planner's ``step`` on the current belief, timed (wall s, for ``plan_time_mean_s``)."""
        kn = self.belief.knowledge
        t_plan0 = time.perf_counter()
        new_traj, info = planner.step(step, traj, kn)
        self.plan_times.append(time.perf_counter() - t_plan0)
        return new_traj, info

    def adopt_plan(self, step: int, traj: Trajectory, new_traj: Trajectory, info: StepInfo) -> _Ending | None:
        """Publish and count the planner's answer; an abort or no move lands the vehicle (infeasible)."""
        if info.aborted:
            self.plan_changed(step, traj, traj, "abort", info.detail)
            detail = f"planner aborted at step {step}: {info.detail}"
            return _Ending("infeasible", detail + "; " + self.safe_land(step))
        changed = not (np.array_equal(new_traj.cells, traj.cells))
        if changed or not np.array_equal(new_traj.modes[1:], traj.modes[1:]):
            self.plan_changed(step, new_traj, traj, _phase_of(self.planner_name, info), info.detail)
        if changed:
            self.replans += 1
        if info.segments > 0 or info.full_replan:
            self.attempts += 1
        if new_traj.steps < 1:
            return _Ending("infeasible", "planner returned no move; " + self.safe_land(step))
        return None

    def leave_cell(self, step: int, traj: Trajectory) -> None:
        """As the vehicle leaves a cell: the next cell's phase and camera mode; count a change of direction."""
        self.phase = self.labels[1] if len(self.labels) > 1 else self.phase
        self.set_mode(step, int(traj.modes[1]))
        d = tuple(int(x) for x in traj.cells[1] - traj.cells[0])
        if self.heading is not None and d != self.heading:
            self.turns += 1
        self.heading = d

    def fly_next(self, traj: Trajectory) -> _Ending | None:
        """Fly to ``traj``'s next cell along its straight run; the ending on a crash or no arrival."""
        res, why = self.fly_move(traj.cells)
        crashed = self.vehicle_notes() or res == "collision"
        if crashed:
            crash = [e for e in self.v.events() if e.kind == "crash"]
            return _Ending("collision", crash[-1].detail if crash else (why or "the vehicle crashed"))
        if res == "timeout":
            return _Ending("timeout", why)
        return None

    def arrive(self, step: int, traj: Trajectory) -> tuple[int, int, int]:
        """Record the arrival in ``traj``'s next cell: the flown mode, its true risk (eq (2)); returns the cell."""
        nxt = _cell(traj.cells[1])
        st = self.v.state()
        mode = self.flown_mode(st.gimbal_pitch)
        risk_step = float(self.truth.fields[mode][nxt])
        self.risk_total += risk_step
        split: tuple = ()
        if self.world.stencils is not None:   # the log cannot rebuild a stencil model's split: say it here
            if self._contrib is None:
                self._contrib = CellContributions(self.world, self.cam)
            ids, vals = self._contrib.at(nxt, mode)
            split = tuple((int(i), float(v)) for i, v in zip(ids, vals))
        inside = bool(self.truth.inside[nxt])
        self.flown_cells.append(nxt)
        self.flown_modes.append(mode)
        self.arrive_t.append(self.now())
        self.publish(StepArrived(self.now(), step, nxt, np.asarray(st.position, dtype=float),
                                 self.mode_names[mode], risk_step, self.risk_total, mode, inside, split))
        return nxt

    def land_at_goal(self) -> None:
        """Land at the goal if asked to and its column is free (else the vehicle stays there)."""
        if self.cfg.land_at_goal and self.column_free(_cell(self.world.goal)):
            self.v.land()
            self.vehicle_notes()

    def vehicle_failure(self, e: VehicleError) -> _Ending:
        """A vehicle command that failed: a collision if the vehicle crashed, else an error."""
        self.vehicle_notes()
        if self.v.state().crashed:
            return _Ending("collision", str(e))
        return _Ending("error", f"vehicle: {e}")

    def stop_pose_samples(self) -> None:
        """Detach the pose listener (PoseSample events stop) even from a vehicle link that is gone."""
        try:
            self.v.remove_listener(self.on_pose)
        except Exception:  # a vehicle link that is gone: nothing to remove
            pass

    def finish(self, status: str, detail: str, reference: np.ndarray, wall0: float) -> MissionResult:
        wall = time.perf_counter() - wall0
        sim = self.now()
        cells = np.array(self.flown_cells, dtype=np.int64)
        modes = np.array(self.flown_modes, dtype=np.int8)
        fc, fm = cells[1:], modes[1:]
        n = len(fc)
        if n:
            inside = self.truth.inside[fc[:, 0], fc[:, 1], fc[:, 2]]
            intrusion = float(np.mean(inside))
            exposure = float(np.mean(inside & (fm == self.nominal)))
            reconf = float(np.mean(fm != self.nominal))
        else:
            intrusion = exposure = reconf = 0.0
        b = self.mission.budget
        step_s = self.cs / self.speed
        completion = (self.arrive_t[-1] - self.step_started) if (status == "goal" and self.arrive_t) else None
        allowance = self.cfg.fixed_allowance_s + self.cfg.turn_allowance_s * self.turns
        budget_s = b.t_plan * step_s
        known_true = self.belief.knowledge.known[:self.world.n_regions]
        crashed = any(e.kind == "crash" for e in self.v.events())
        summary = {
            "planner": self.planner_name, "world": self.world_name, "seed": self.seed,
            "perception": self.perception_name, "status": status, "detail": detail,
            "reached": status == "goal", "crashed": bool(crashed or status == "collision"),
            "exploration_rate": self.er, "regions": int(self.world.n_regions),
            "regions_known_before_flight": int(self.prior.sum()),
            "regions_detected_in_flight": int(known_true.sum() - self.prior.sum()),
            "extra_regions": int(self.extra_regions), "dropped_detections": int(self.dropped),
            "steps": n, "t_b": float(b.t_b), "t_plan": float(b.t_plan), "within_t_plan": bool(n <= b.t_plan + 1e-9),
            "pr": float(self.risk_total), "completion_time_s": completion, "step_seconds": step_s,
            "time_budget_s": budget_s, "time_allowance_s": allowance, "turns": self.turns,
            "within_budget": bool(completion is not None and n <= b.t_plan + 1e-9
                                  and completion <= budget_s + allowance),
            "intrusion_rate": intrusion, "exposure_rate": exposure, "reconfiguration_rate": reconf,
            "reconfigurations": self.mode_changes, "replans": self.replans,
            "replanning_rate": self.replans / len(self.plan_times) if self.plan_times else 0.0,
            "replan_attempt_rate": self.attempts / len(self.plan_times) if self.plan_times else 0.0,
            "plan_time_mean_s": float(np.mean(self.plan_times)) if self.plan_times else 0.0,
            "frames": self.frames, "camera_images": self.images, "detections": self.detections,
            "risk_model": str(getattr(self.sc, "risk_model", "") or ""),
            "frames_measured": len(self.measure_times),
            "measure_time_mean_s": float(np.mean(self.measure_times)) if self.measure_times else 0.0,
            "camera_coupled": self.cfg.couple_camera,
            "sim_time_s": sim, "wall_time_s": wall, "realtime_factor": sim / wall if wall > 0 else None,
            "event_errors": list(self.bus.errors),
        }
        self.publish(RunEnded(sim, status, detail, summary))
        return MissionResult(status, detail, summary, cells, modes, reference)


def run_mission(scenario, vehicle, perception, planner: str, bus: EventBus | None = None, *, seed: int = 0,
                exploration_rate: float | None = None, config: MissionConfig | None = None,
                perception_name: str = "", world_name: str | None = None, meter=None) -> MissionResult:
    """Fly ``scenario``'s mission with ``vehicle`` (a :class:`scmp_sim.vehicle.Vehicle`, on the
    ground at the start column) and ``perception``; every event goes to ``bus``.

    planner: scmp | pp | sc | exact | exact-nocam (or the planner/online.py names); seed draws the
    prior map (a share ``exploration_rate`` of the true regions, default the world's share).
    meter: an exposure meter (``measure(frame, mode_name) -> FrameExposure``,
    scmp_sim.sensing.exposure_meter.ExposureMeter, built by the composition root) measures
    every frame with pixels and publishes :class:`FrameExposed`; None measures nothing.
    Returns the :class:`MissionResult`; never raises for a failed flight (the status says what
    happened) except :class:`MissionError` for a mission it cannot start and KeyboardInterrupt.
    """
    run = _Run(scenario, vehicle, perception, planner, bus or EventBus(), seed, exploration_rate,
               config or MissionConfig(), perception_name, world_name or scenario.name, meter)
    return run.run()
