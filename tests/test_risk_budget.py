"""Eq (1)/(2) risk model and eq (3)/(6) time budget against hand-computed values."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from planner.exact import Window, phi
from planner.model import (DEFAULT_RISK_CLASSES, CameraConfig, CameraMode, GridWorld, RiskClass,
                           TimeBudget, manhattan)
from planner.online import full_window
from planner.risk import RiskMap, influence_mask, pr, risk_field, true_fields

SPARSE, MEDIUM, DENSE = DEFAULT_RISK_CLASSES


# ---------------------------------------------------------------- eq (1), one region


@pytest.mark.parametrize("d, expected", [
    (1.0, 8 * math.exp(-0.25)),            # (ws/2) d^2 = 0.25 * 1
    (math.sqrt(2), 8 * math.exp(-0.5)),
    (math.sqrt(3), 8 * math.exp(-0.75)),
    (2.0, 8 * math.exp(-1.0)),             # r_high is inclusive
    (math.sqrt(5), 0.0),                   # beyond r_high
    (3.0, 0.0),
    (0.0, math.inf),                       # inside r_low: denied
    (0.5, math.inf),                       # r_low is inclusive
])
def test_pr_sparse_hand_values(d, expected):
    got = pr(d, SPARSE, 0.5)
    if math.isinf(expected):
        assert got == math.inf
    else:
        assert got == pytest.approx(expected, rel=1e-12, abs=0.0)


def test_pr_depends_on_ws_and_class():
    assert pr(1.0, SPARSE, 1.0) == pytest.approx(8 * math.exp(-0.5), rel=1e-12)
    assert pr(1.0, MEDIUM, 0.5) == pytest.approx(5 * math.exp(-0.25), rel=1e-12)
    assert pr(math.sqrt(2), MEDIUM, 0.5) == pytest.approx(5 * math.exp(-0.5), rel=1e-12)
    assert pr(1.5, MEDIUM, 0.5) == pytest.approx(5 * math.exp(-0.25 * 2.25), rel=1e-12)
    assert pr(math.sqrt(3), MEDIUM, 0.5) == 0.0          # 1.732 > 1.5
    assert pr(1.0, DENSE, 0.5) == pytest.approx(2 * math.exp(-0.25), rel=1e-12)
    assert pr(math.sqrt(2), DENSE, 0.5) == 0.0           # 1.414 > 1
    # a more protective configuration (larger ws) never increases the risk
    for d in (0.7, 1.0, 1.3, 1.9, 2.0):
        assert pr(d, SPARSE, 1.0) < pr(d, SPARSE, 0.5)


def _field_reference(shape, centres, classes, risk_classes, ws):
    """Per-cell eq (2) by a plain loop over cells and regions with :func:`pr`."""
    out = np.zeros(shape)
    for cell in itertools.product(*(range(s) for s in shape)):
        tot = 0.0
        for c, k in zip(centres, classes):
            tot += pr(math.dist(cell, c), risk_classes[k], ws)
        out[cell] = tot
    return out


def test_risk_field_single_sparse_region_hand_values():
    f = risk_field((7, 7, 7), np.array([[3, 3, 3]]), np.array([0]), DEFAULT_RISK_CLASSES, 0.5)
    assert f[3, 3, 3] == math.inf
    assert f[4, 3, 3] == pytest.approx(8 * math.exp(-0.25), rel=1e-12)
    assert f[3, 2, 3] == pytest.approx(8 * math.exp(-0.25), rel=1e-12)
    assert f[4, 4, 3] == pytest.approx(8 * math.exp(-0.5), rel=1e-12)
    assert f[4, 4, 4] == pytest.approx(8 * math.exp(-0.75), rel=1e-12)
    assert f[5, 3, 3] == pytest.approx(8 * math.exp(-1.0), rel=1e-12)   # d = 2 inclusive
    assert f[3, 3, 1] == pytest.approx(8 * math.exp(-1.0), rel=1e-12)
    assert f[5, 4, 3] == 0.0                                            # d = sqrt(5) > 2
    assert f[5, 5, 3] == 0.0
    assert f[0, 0, 0] == 0.0
    # the support is exactly the 33 cells with d <= 2 (d^2 = 0, 1, 2, 3, 4: 1 + 6 + 12 + 8 + 6)
    assert int(np.count_nonzero(f)) == 33
    assert int(np.count_nonzero(np.isinf(f))) == 1


@pytest.mark.parametrize("ws", [0.5, 1.0, 0.25])
def test_risk_field_matches_reference_loop(ws):
    rng = np.random.default_rng(7)
    shape = (6, 5, 4)
    centres = np.stack([rng.integers(0, s, size=9) for s in shape], axis=1)  # some on borders
    centres[0] = (0, 0, 0)
    centres[1] = (5, 4, 3)
    classes = rng.integers(0, 3, size=9)
    got = risk_field(shape, centres, classes, DEFAULT_RISK_CLASSES, ws)
    ref = _field_reference(shape, centres, classes, DEFAULT_RISK_CLASSES, ws)
    assert np.array_equal(np.isinf(got), np.isinf(ref))
    fin = np.isfinite(ref)
    np.testing.assert_allclose(got[fin], ref[fin], rtol=1e-12, atol=1e-15)
    assert got.dtype == np.float64 and got.shape == shape


def test_overlapping_regions_sum_eq2():
    """Two regions: the cell's risk is the sum of both eq (1) terms (eq 2)."""
    centres = np.array([[2, 2, 2], [3, 2, 2]])
    classes = np.array([0, 2])  # sparse at (2,2,2), dense at (3,2,2)
    f = risk_field((6, 5, 5), centres, classes, DEFAULT_RISK_CLASSES, 0.5)
    # (4,2,2): sparse d = 2 -> 8 e^-1, dense d = 1 -> 2 e^-0.25
    assert f[4, 2, 2] == pytest.approx(8 * math.exp(-1) + 2 * math.exp(-0.25), rel=1e-12)
    # (3,3,2): sparse d = sqrt2 -> 8 e^-0.5, dense d = 1 -> 2 e^-0.25
    assert f[3, 3, 2] == pytest.approx(8 * math.exp(-0.5) + 2 * math.exp(-0.25), rel=1e-12)
    # (4,3,2): sparse d = sqrt5 -> 0, dense d = sqrt2 -> 0
    assert f[4, 3, 2] == 0.0
    # each centre lies in the other's risk zone, but its own r_low keeps it denied
    assert f[2, 2, 2] == math.inf and f[3, 2, 2] == math.inf
    # same centre twice: twice the risk
    g = risk_field((5, 5, 5), np.array([[2, 2, 2], [2, 2, 2]]), np.array([1, 1]), DEFAULT_RISK_CLASSES, 0.5)
    assert g[3, 2, 2] == pytest.approx(2 * 5 * math.exp(-0.25), rel=1e-12)


def test_zero_radius_class_and_custom_radii():
    point = RiskClass("point", h=3.0, r_low=0.0, r_high=0.0)
    f = risk_field((3, 3, 3), np.array([[1, 1, 1]]), np.array([0]), (point,), 0.5)
    assert f[1, 1, 1] == math.inf
    assert np.count_nonzero(f) == 1
    # r_low > 0 so that the 6 neighbours (d = 1) are denied too
    wide = RiskClass("wide", h=1.0, r_low=1.0, r_high=1.5)
    g = risk_field((3, 3, 3), np.array([[1, 1, 1]]), np.array([0]), (wide,), 0.5)
    assert g[1, 1, 1] == math.inf and g[0, 1, 1] == math.inf and g[1, 1, 2] == math.inf
    assert g[0, 0, 1] == pytest.approx(math.exp(-0.5), rel=1e-12)
    assert g[0, 0, 0] == 0.0  # sqrt3 > 1.5


def test_influence_mask_is_d_le_r_high():
    centres = np.array([[3, 3, 3], [0, 0, 0]])
    classes = np.array([1, 2])  # medium (1.5), dense (1)
    m = influence_mask((7, 7, 7), centres, classes, DEFAULT_RISK_CLASSES)
    for cell in itertools.product(range(7), repeat=3):
        inside = math.dist(cell, (3, 3, 3)) <= 1.5 or math.dist(cell, (0, 0, 0)) <= 1.0
        assert bool(m[cell]) == inside, cell


# ---------------------------------------------------------------- camera modes and RiskMap


def test_camera_allowed_excludes_lower_ws():
    cam = CameraConfig((CameraMode("low", 0.3), CameraMode("nom", 0.5), CameraMode("hi", 0.8),
                        CameraMode("same", 0.5)), nominal=1)
    assert cam.ws0 == 0.5
    assert cam.allowed == (1, 2, 3)
    assert 0 not in cam.allowed
    assert cam.privacy == 2
    np.testing.assert_array_equal(cam.ws, [0.3, 0.5, 0.8, 0.5])
    default = CameraConfig()
    assert default.allowed == (0, 1) and default.privacy == 1 and default.ws0 == 0.5
    only = CameraConfig((CameraMode("a", 0.2), CameraMode("b", 0.9)), nominal=1)
    assert only.allowed == (1,) and only.privacy == 1


def _world(shape, centres, classes, start=(0, 0, 0), goal=None, risk_classes=DEFAULT_RISK_CLASSES):
    goal = tuple(s - 1 for s in shape) if goal is None else goal
    return GridWorld(np.zeros(shape, bool), np.array(centres).reshape(-1, 3), np.array(classes),
                     start, goal, risk_classes)


def test_best_allowed_min_over_allowed_modes_ties_keep_nominal():
    cam = CameraConfig((CameraMode("blur-less", 0.2), CameraMode("privacy", 1.0),
                        CameraMode("nominal", 0.5), CameraMode("mid", 0.7)), nominal=2)
    w = _world((8, 8, 8), [[2, 2, 2], [5, 5, 5], [4, 2, 2]], [0, 1, 2])
    rm = RiskMap(w, cam, np.ones(3, bool))
    best, modes = rm.best_allowed()
    allowed = list(cam.allowed)
    assert allowed == [1, 2, 3]
    expect = rm.fields[allowed].min(axis=0)
    np.testing.assert_array_equal(best, expect)
    assert set(np.unique(modes)) <= set(allowed)          # mode 0 (ws < ws0) never chosen
    picked = np.take_along_axis(rm.fields, modes[None].astype(np.int64), axis=0)[0]
    np.testing.assert_array_equal(picked, best)
    finite_risky = np.isfinite(best) & (best > 0)
    assert finite_risky.any()
    # a finite positive risk is strictly lowest at the largest ws: privacy mode
    assert np.all(modes[finite_risky] == 1)
    # zero or inf risk: all modes tie and the nominal is kept
    assert np.all(modes[~finite_risky] == 2)
    np.testing.assert_array_equal(rm.nominal, rm.fields[2])


def test_best_allowed_tie_between_non_nominal_keeps_lowest_index():
    cam = CameraConfig((CameraMode("a", 1.0), CameraMode("b", 1.0), CameraMode("nom", 0.5)), nominal=2)
    w = _world((5, 5, 5), [[2, 2, 2]], [0])
    rm = RiskMap(w, cam, np.ones(1, bool))
    best, modes = rm.best_allowed()
    assert modes[3, 2, 2] == 0                           # a and b tie, a has the lower index
    assert best[3, 2, 2] == pytest.approx(8 * math.exp(-0.5), rel=1e-12)
    assert modes[0, 0, 0] == 2 and best[0, 0, 0] == 0.0


def test_best_allowed_single_mode_is_nominal_field():
    cam = CameraConfig((CameraMode("only", 0.5),))
    w = _world((5, 5, 5), [[2, 2, 2]], [1])
    rm = RiskMap(w, cam, np.ones(1, bool))
    best, modes = rm.best_allowed()
    np.testing.assert_array_equal(best, rm.nominal)
    assert np.all(modes == 0)


def test_riskmap_incremental_add_equals_fresh_field():
    rng = np.random.default_rng(3)
    shape = (9, 8, 7)
    n = 25
    centres = np.stack([rng.integers(0, s, size=n) for s in shape], axis=1)
    classes = rng.integers(0, 3, size=n)
    w = GridWorld(np.zeros(shape, bool), centres, classes, (0, 0, 0), (8, 7, 6))
    cam = CameraConfig()
    rm = RiskMap(w, cam)
    assert not rm.known.any() and np.all(rm.fields == 0) and rm.version == 0
    order = rng.permutation(n)
    known = np.zeros(n, bool)
    version = 0
    for chunk in np.array_split(order, 6):
        # repeated ids and already-known ids must not be added twice
        ids = np.concatenate([chunk, chunk, np.flatnonzero(known)[:2]])
        new = rm.add(ids)
        assert set(new.tolist()) == set(chunk.tolist())
        known[chunk] = True
        version += 1
        assert rm.version == version
        np.testing.assert_array_equal(rm.known, known)
        for k, mode in enumerate(cam.modes):
            fresh = risk_field(shape, centres[known], classes[known], w.risk_classes, mode.ws)
            assert np.array_equal(np.isinf(rm.fields[k]), np.isinf(fresh))
            fin = np.isfinite(fresh)
            np.testing.assert_allclose(rm.fields[k][fin], fresh[fin], rtol=1e-12, atol=1e-12)
    # adding nothing new changes nothing, not even the version
    before = rm.fields.copy()
    assert len(rm.add(np.arange(n))) == 0
    assert rm.version == version
    np.testing.assert_array_equal(rm.fields, before)
    # a RiskMap built with the prior equals the incremental one and the ground truth
    full = RiskMap(w, cam, np.ones(n, bool))
    np.testing.assert_allclose(full.fields, rm.fields, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(true_fields(w, cam), rm.fields, rtol=1e-12, atol=1e-12)


def test_riskmap_prior_subset():
    w = _world((6, 6, 6), [[1, 1, 1], [4, 4, 4]], [0, 0])
    rm = RiskMap(w, CameraConfig(), np.array([False, True]))
    assert rm.known.tolist() == [False, True]
    assert rm.nominal[1, 1, 1] == 0.0 and rm.nominal[4, 4, 4] == math.inf
    assert rm.nominal[4, 4, 3] == pytest.approx(8 * math.exp(-0.25), rel=1e-12)
    assert rm.fields[1][4, 4, 3] == pytest.approx(8 * math.exp(-0.5), rel=1e-12)


# ---------------------------------------------------------------- eq (3) / (6): phi and budget


def test_time_budget_t_plan():
    b = TimeBudget(32)
    assert b.delta == 0.125 and b.eta == 1.0
    assert b.t_plan == 36.0
    assert TimeBudget(30, 0.125).t_plan == pytest.approx(33.75)
    assert TimeBudget(10, 0.0).t_plan == 10.0
    assert Window(32, 36).max_steps == 36
    assert Window(30, 33.75).max_steps == 33
    assert Window(0, 0.0).max_steps == 0
    assert Window(-3, -0.5).max_steps == -1


@pytest.mark.parametrize("eta", [1.0, 2.0, 3.5])
def test_phi_hand_values(eta):
    t_opt, t_plan = 32.0, 36.0
    for tau in (0, 1, 20, 31, 32):
        assert phi(tau, t_opt, t_plan, eta) == 1.0
    assert phi(33, t_opt, t_plan, eta) == pytest.approx(eta * math.exp(0.25), rel=1e-12)
    assert phi(34, t_opt, t_plan, eta) == pytest.approx(eta * math.exp(0.5), rel=1e-12)
    assert phi(35.5, t_opt, t_plan, eta) == pytest.approx(eta * math.exp(3.5 / 4), rel=1e-12)
    assert phi(36, t_opt, t_plan, eta) == pytest.approx(eta * math.e, rel=1e-12)   # T_plan inclusive
    assert phi(36.5, t_opt, t_plan, eta) == math.inf
    assert phi(37, t_opt, t_plan, eta) == math.inf
    # non-decreasing in tau (eta >= 1): the solver's tie rule relies on it
    vals = [phi(t / 4, t_opt, t_plan, eta) for t in range(0, 4 * 37)]
    assert all(a <= b for a, b in zip(vals, vals[1:]))


def test_phi_degenerate_windows():
    # T_opt == T_plan (delta = 0): 1 up to it, infeasible beyond
    assert phi(10, 10, 10, 2.0) == 1.0
    assert phi(11, 10, 10, 2.0) == math.inf
    # eq (6) windows may have a negative T'_opt
    assert phi(2, -1.0, 3.0, 1.0) == pytest.approx(math.exp(3 / 4), rel=1e-12)
    assert phi(0, -1.0, 3.0, 1.0) == pytest.approx(math.exp(1 / 4), rel=1e-12)


@pytest.mark.parametrize("elapsed", [0, 1, 5, 31, 33])
def test_eq6_window_equals_absolute_eq3(elapsed):
    """phi'(tau) with T'_opt = T_b - tau_s, T'_plan = (1+delta) T_b - tau_s is phi(tau_s + tau)."""
    b = TimeBudget(32, 0.125, 2.0)
    w = full_window(b, elapsed)
    assert w.t_opt == 32 - elapsed and w.t_plan == 36 - elapsed and w.eta == 2.0
    for tau in range(0, 40 - elapsed):
        a = phi(tau, w.t_opt, w.t_plan, w.eta)
        e = phi(elapsed + tau, b.t_b, b.t_plan, b.eta)
        assert (a == e) if math.isinf(e) else a == pytest.approx(e, rel=1e-12)


def test_manhattan():
    assert manhattan((0, 0, 0), (9, 9, 9)) == 27
    assert manhattan((3, 1, 4), (1, 5, 9)) == 2 + 4 + 5
    assert manhattan((2, 2, 2), (2, 2, 2)) == 0
