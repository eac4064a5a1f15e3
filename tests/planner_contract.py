"""The planner axis's contract: what every flown grid episode of every planner must satisfy.

Shared by the planner property tests (tests/test_planners.py) and the conformance tests of the
planner registry (tests/test_registries.py), which run it on every registered planner.
"""

from __future__ import annotations

import math

import numpy as np
import pytest


def check_flight(name, r, mission, truth):
    """Invariants every flown episode must satisfy."""
    world, budget, cam = mission.world, mission.budget, mission.camera
    assert r.planner == name
    assert r.status in ("reached", "infeasible", "collision", "timeout")
    if r.detail.startswith("reference:"):
        assert r.status == "infeasible" and r.steps == 0
        return
    path, modes = r.path, r.modes
    assert len(path) == r.steps + 1 == len(modes)
    assert tuple(path[0]) == tuple(world.start)
    if r.steps:
        assert np.all(np.abs(np.diff(path, axis=0)).sum(axis=1) == 1), f"{name}: path not 6-connected"
    assert np.all(path >= 0) and np.all(path < np.array(world.shape))
    if r.status == "reached":
        assert tuple(path[-1]) == tuple(world.goal)
    else:
        assert tuple(path[-1]) != tuple(world.goal)
    fc, fm = path[1:], modes[1:]
    # never an obstacle, never an r_low zone
    assert not np.any(world.obstacles[fc[:, 0], fc[:, 1], fc[:, 2]]), f"{name} entered an obstacle"
    assert not np.any(truth.forbidden[fc[:, 0], fc[:, 1], fc[:, 2]]), f"{name} entered a forbidden cell"
    assert r.status != "collision"
    assert r.status == "infeasible" or r.steps <= math.floor(budget.t_plan + 1e-9)
    # camera modes: only those allowed by eq (8) (ws_k >= ws_0); nominal at the start
    assert modes[0] == cam.nominal
    assert set(np.unique(fm).tolist()) <= set(cam.allowed)
    # metrics recomputed from the recorded flight
    if r.steps:
        true_risk = float(np.sum(truth.fields[fm, fc[:, 0], fc[:, 1], fc[:, 2]]))
        assert math.isfinite(r.risk)
        assert r.risk == pytest.approx(true_risk, rel=1e-12, abs=1e-12)
        inside = truth.inside[fc[:, 0], fc[:, 1], fc[:, 2]]
        assert r.intrusion_rate == pytest.approx(float(np.mean(inside)))
        assert r.exposure_rate == pytest.approx(float(np.mean(inside & (fm == cam.nominal))))
        assert r.reconfiguration_rate == pytest.approx(float(np.mean(fm != cam.nominal)))
    else:
        assert r.risk == 0.0
    assert 0.0 <= r.replanning_rate <= 1.0
    assert len(r.reference) >= 1 and tuple(r.reference[0]) == tuple(world.start)
    assert len(r.reference) - 1 <= math.floor(budget.t_plan + 1e-9)
