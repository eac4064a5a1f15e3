"""A run's event stream without the simulator: a grid-level flight with the real planner.

:func:`grid_events` flies a scenario's mission the way ``planner.episode.run_episode`` does
(sense through the mission's grid sensing model, as the grid episode does: the paper's view
radius, or the camera's view table under the camera model; plan with SC-MP / PP / SC / EXACT,
move one cell),
and publishes the same events the physical mission loop does (``scmp_sim.mission.events``): RunStarted
with the real buildings, regions and reference plan, PlanChanged with the phase that produced
each change, StepArrived, MapUpdate, and PoseSample at ``pose_hz`` along straight moves between
cell centres at the cruise speed (heading along the move, gimbal at the camera mode's pitch).

Why: the viewers, the video recorder and their tests need a real-looking run (real world, real
plans, real phases) without paying for physics; it also previews a world's flight in a viewer
in seconds. It is not a simulation: there is no dynamics, no camera images and no perception (regions
are found by the grid sensing model, as in the grid evaluation).
"""

from __future__ import annotations

import math
from typing import Iterator

import numpy as np
from shapely.geometry import MultiPolygon

from planner.episode import GroundTruth
from planner.exact import Infeasible
from planner.online import Knowledge, Trajectory, make_planner
from planner.sensing import make_sensor

from scmp_sim.mission.events import (
    BuildingInfo,
    CameraModeChanged,
    MapUpdate,
    PlanChanged,
    PoseSample,
    RegionInfo,
    RunEnded,
    RunStarted,
    StepArrived,
)
from scmp_sim.vehicle.camera_modes import load_camera_modes
from scmp_sim.world.city import BuildingClass
from scmp_sim.world.mesh import grid_city

#: Gimbal pitch (rad) per planner camera mode, from params.toml's [camera_modes].
MODE_PITCH = {name: m.pitch_rad for name, m in load_camera_modes().items()}


def buildings_of(scenario) -> tuple[BuildingInfo, ...]:
    """BuildingInfo of every non-ignored building of the scenario's city (or of its grid as
    one-cell boxes for a pure grid world)."""


    city = scenario.city
    if city is None:
        city = grid_city(scenario.mission.world, scenario.cell_size)
    out = []
    for i, b in enumerate(city.buildings):
        if b.cls is BuildingClass.IGNORED or b.footprint is None or b.footprint.is_empty:
            continue
        polys = list(b.footprint.geoms) if isinstance(b.footprint, MultiPolygon) else [b.footprint]
        for poly in polys:
            out.append(BuildingInfo(i, b.cls.value, np.asarray(poly.exterior.coords)[:, :2], float(b.base),
                                    float(b.height)))
    return tuple(out)


def regions_of(scenario) -> tuple[RegionInfo, ...]:
    """RegionInfo of every true private region (radii in metres, centre at the cell centre)."""
    w = scenario.mission.world
    cs = scenario.cell_size
    origin = _origin(scenario)
    out = []
    for m, (c, k) in enumerate(zip(w.region_centres, w.region_classes)):
        rc = w.risk_classes[int(k)]
        cell = tuple(int(v) for v in c)
        out.append(RegionInfo(m, rc.name, cell, origin + (np.asarray(cell, dtype=float) + 0.5) * cs,
                              rc.r_low * cs, rc.r_high * cs, bool(scenario.prior[m])))
    return tuple(out)


def _origin(scenario) -> np.ndarray:
    if scenario.grid is not None:
        e0, n0 = scenario.grid.spec.origin
        return np.array([float(e0), float(n0), 0.0])
    return np.zeros(3)


def _quat_yaw(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])


def grid_events(scenario, planner: str = "SC-MP", pose_hz: float = 5.0, seed: int = 0,
                max_steps: int | None = None) -> Iterator:
    """Yield the events of a grid-level flight of ``scenario`` with ``planner`` (see module doc).

    pose_hz: PoseSample rate in simulated seconds (a move of one cell takes cell_size /
    cruise_speed s); max_steps: stop after that many moves (status 'timeout')."""

    sc = scenario
    mission = sc.mission
    w = mission.world
    names = tuple(m.name for m in mission.camera.modes)
    nominal = mission.camera.nominal
    cs, speed = float(sc.cell_size), float(sc.cruise_speed)
    origin = _origin(sc)
    centre = lambda c: origin + (np.asarray(c, dtype=float) + 0.5) * cs     # noqa: E731
    truth = GroundTruth(mission)
    knowledge = Knowledge(w, mission.camera, sc.prior)
    sensor = make_sensor(w, sc.view_radius, mission.sensing)
    pl = make_planner(planner)
    ref = pl.start(mission, knowledge)
    t = 0.0
    if isinstance(ref, Infeasible):
        raise ValueError(f"{sc.name}: no reference path: {ref}")
    yield RunStarted(t, sc.name, pl.name, "grid-view-radius", seed, tuple(int(x) for x in w.shape), cs, origin,
                     tuple(int(v) for v in w.start), tuple(int(v) for v in w.goal), int(mission.budget.t_plan),
                     speed, names, ref.cells.copy(), buildings_of(sc), regions_of(sc))
    yield PlanChanged(t, 0, "reference", ref.cells.copy(), ref.modes.copy(), "offline reference (4)")
    traj: Trajectory = ref
    pos = tuple(int(v) for v in w.start)
    mode = names[int(traj.modes[0])]
    risk = 0.0
    dt_move = cs / speed
    dt_pose = 1.0 / float(pose_hz)
    phase = "reference"
    cap = max_steps if max_steps is not None else int(4 * mission.budget.t_plan) + 10
    yaw = 0.0
    step = 0
    status, detail = "goal", ""
    yield PoseSample(t, centre(pos), np.zeros(3), _quat_yaw(yaw), MODE_PITCH.get(mode, -math.pi / 2), 0.0, mode,
                     risk, phase)
    while pos != tuple(int(v) for v in w.goal):
        if step >= cap:
            status, detail = "timeout", f"not at the goal after {cap} steps"
            break
        new_ids = knowledge.detect(sensor.sense(pos, int(traj.modes[0])))
        if len(new_ids):
            yield MapUpdate(t, step, (), tuple(int(i) for i in new_ids), ())
        new, info = pl.step(step, traj, knowledge)
        if info.aborted:
            status, detail = "infeasible", info.detail
            break
        changed = not np.array_equal(new.cells, traj.cells)
        cam_changed = not np.array_equal(new.modes, traj.modes)
        if changed or cam_changed:
            if info.full_replan:
                ph = "full"
            elif info.solved_by_8:
                ph = "phase2"
            elif info.solved_by_7:
                ph = "phase1"
            elif changed:
                ph = "full"
            else:
                ph = "sc"
            phase = ph
            yield PlanChanged(t, step, ph, new.cells.copy(), new.modes.copy(), info.detail)
        nxt = tuple(int(v) for v in new.cells[1])
        nmode = names[int(new.modes[1])]
        if nmode != mode:
            yield CameraModeChanged(t, step, nmode, mode)
            mode = nmode
        a, b = centre(pos), centre(nxt)
        d = b - a
        if np.linalg.norm(d[:2]) > 1e-9:
            yaw = math.atan2(d[1], d[0])
        vel = d / dt_move
        n = max(1, int(round(dt_move / dt_pose)))
        seg_phase = phase if phase != "reference" or nmode == names[nominal] else "phase2"
        step_risk = float(truth.fields[int(new.modes[1]), nxt[0], nxt[1], nxt[2]])
        for k in range(1, n + 1):
            f = k / n
            yield PoseSample(t + f * dt_move, a + f * d, vel, _quat_yaw(yaw), MODE_PITCH.get(mode, -math.pi / 2), 0.0,
                             mode, risk + (step_risk if k == n else 0.0), seg_phase)
        t += dt_move
        step += 1
        risk += step_risk
        pos = nxt
        yield StepArrived(t, step, pos, b, mode, step_risk, risk)
        traj = Trajectory(new.cells[1:], new.modes[1:])
    yield RunEnded(t, status, detail, {"planner": pl.name, "world": sc.name, "steps": step, "risk": risk,
                                       "status": status})


def with_camera_segment(events: list, after_step: int, cells: int = 4, mode: int = 1) -> list:
    """The events with one phase-2 PlanChanged added after StepArrived ``after_step``: the
    plan then in force, with the camera mode set to ``mode`` on its next ``cells`` cells (what
    SC-MP's eq (8) publishes when it reconfigures the camera over a segment). For viewers'
    tests and demos on worlds whose grid flight needs no reconfiguration."""
    out, plan = [], None
    for ev in events:
        out.append(ev)
        if ev.kind == "plan":
            plan = ev
        if ev.kind == "step" and ev.step == after_step and plan is not None:
            cells_now = [tuple(int(v) for v in c) for c in plan.cells]
            here = tuple(int(v) for v in ev.cell)
            if here not in cells_now:
                continue
            k = cells_now.index(here)
            rest = np.asarray(plan.cells[k:], dtype=np.int64)
            modes = np.asarray(plan.modes[k:], dtype=np.int8).copy()
            modes[1:1 + cells] = mode
            plan = PlanChanged(ev.t, ev.step, "phase2", rest, modes, "camera reconfigured on a segment (8)")
            out.append(plan)
    return out
