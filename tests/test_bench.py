"""The heap label-setting baseline (planner.labelsetting) and ``scmp-sim bench planner``."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from planner import exact, labelsetting
from planner.exact import Infeasible, Plan, Window
from planner.generate import random_world
from planner.model import TimeBudget
from planner.online import Knowledge, Mission, full_window
from scmp_sim.bench import planner as bench
from scmp_sim.cli import bench as cli_bench
from scmp_sim.errors import UserError


def _random_instance(rng: np.random.Generator):
    shape = tuple(int(k) for k in rng.integers(1, 6, size=3))
    cost = rng.choice([0.0, 0.0, 0.5, 1.0, 3.0, np.inf], size=shape) * rng.uniform(0.5, 1.5, size=shape)
    cost = np.where(np.isnan(cost), np.inf, cost)
    start = tuple(int(rng.integers(0, k)) for k in shape)
    goal = tuple(int(rng.integers(0, k)) for k in shape)
    d = sum(abs(a - b) for a, b in zip(start, goal))
    t_opt = d * rng.uniform(0.7, 1.5)
    window = Window(t_opt, t_opt * (1.0 + rng.uniform(0.0, 0.7)), float(rng.choice([1.0, 1.5])))
    return cost, start, goal, window


def _check_same(cost, start, goal, window, a, b):
    assert type(a) is type(b), (a, b)
    if isinstance(a, Infeasible):
        assert a.reason == b.reason
        return
    assert math.isclose(a.objective, b.objective, rel_tol=1e-9, abs_tol=1e-12), (a.objective, b.objective)
    # The baseline's own path must be a valid walk whose cost and penalty give its objective.
    p = b.path
    assert tuple(p[0]) == tuple(start) and tuple(p[-1]) == tuple(goal)
    assert np.all(np.abs(np.diff(p, axis=0)).sum(axis=1) == 1)
    assert b.steps <= window.max_steps
    entered = cost[p[1:, 0], p[1:, 1], p[1:, 2]]
    assert np.all(np.isfinite(entered))
    assert math.isclose(float(entered.sum()), b.risk, rel_tol=1e-9, abs_tol=1e-12)
    assert math.isclose(exact.phi(b.steps, window.t_opt, window.t_plan, window.eta) * b.risk,
                        b.objective, rel_tol=1e-9, abs_tol=1e-12)
    assert b.steps == a.steps  # same tie-break: fewest steps among equal objectives


@pytest.mark.parametrize("dominance", [False, True])
def test_heap_equals_exact_on_random_tiny_grids(dominance):
    rng = np.random.default_rng(20240601)
    plans = 0
    for _ in range(150):
        cost, start, goal, window = _random_instance(rng)
        a = exact.solve(cost, start, goal, window)
        b = labelsetting.solve(cost, start, goal, window, dominance=dominance)
        _check_same(cost, start, goal, window, a, b)
        plans += isinstance(a, Plan)
    assert plans >= 100  # most instances are feasible: the objective is really compared


def test_heap_equals_exact_on_problem_8_of_generated_worlds():
    for seed in range(40):
        rng = np.random.default_rng(seed)
        shape = (int(rng.integers(3, 8)), int(rng.integers(3, 8)), int(rng.integers(2, 5)))
        budget = bench.budget_for(shape)
        world = random_world(rng, shape, 0.3, 0.1, max_moves=int(budget.t_plan + 1e-9)).world
        mission = Mission(world, budget)
        kn = Knowledge(world, mission.camera, np.ones(world.n_regions, dtype=bool))
        cost, modes = kn.cost_best()
        w = full_window(budget, 0)
        a = exact.solve(cost, world.start, world.goal, w, modes)
        b = labelsetting.solve(cost, world.start, world.goal, w, modes)
        _check_same(cost, world.start, world.goal, w, a, b)
        assert isinstance(a, Plan)
        assert np.array_equal(b.modes, modes[b.path[1:, 0], b.path[1:, 1], b.path[1:, 2]])


def test_heap_time_cap_reports_capped():
    rng = np.random.default_rng(3)
    cost = rng.uniform(0.1, 1.0, size=(20, 20, 10))
    stats: list = []
    res = labelsetting.solve(cost, (0, 0, 0), (19, 19, 9), Window(40, 60), time_cap=0.0, stats=stats)
    assert isinstance(res, labelsetting.Capped) and not res.feasible
    assert "capped" in str(res)
    assert stats and stats[0].labels_settled == res.labels_settled > 0
    done = labelsetting.solve(cost, (0, 0, 0), (19, 19, 9), Window(40, 60), time_cap=60.0)
    assert isinstance(done, Plan)
    assert math.isclose(done.objective, exact.solve(cost, (0, 0, 0), (19, 19, 9), Window(40, 60)).objective,
                        rel_tol=1e-9)


def test_heap_trivial_cases_match_exact():
    cost = np.zeros((3, 3, 1))
    cost[1, :, 0] = np.inf
    for start, goal, w in [((0, 0, 0), (0, 0, 0), Window(0, 0)),   # start == goal
                           ((0, 0, 0), (2, 2, 0), Window(4, 8)),   # wall: unreachable
                           ((0, 0, 0), (0, 2, 0), Window(1, 1)),   # budget too small
                           ((0, 0, 0), (1, 1, 0), Window(2, 4))]:  # goal blocked
        _check_same(cost, start, goal, w, exact.solve(cost, start, goal, w),
                    labelsetting.solve(cost, start, goal, w))


def _parser():
    p = argparse.ArgumentParser(prog="scmp-sim")
    sub = p.add_subparsers(dest="command", required=True)
    cli_bench.register(sub)
    return p


def test_bench_planner_quick_writes_table(tmp_path, capsys):
    out = tmp_path / "BENCH.md"
    out.write_text("# Benchmarks\n\n<!-- BEGIN other -->\n## Other\nkeep me\n<!-- END other -->\n")
    args = _parser().parse_args(["bench", "planner", "--quick", "--episodes", "4", "--out", str(out)])
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert "heap/exact" in printed and "episodes/min" in printed
    text = out.read_text()
    assert "keep me" in text  # another benchmark's section survives
    assert text.count("<!-- BEGIN planner -->") == 1 and "<!-- END planner -->" in text
    assert "| grid | T_plan | exact (8) |" in text
    assert "| 6x6x4 |" in text and "| 8x8x4 |" in text
    assert "CPU:" in text and "numpy" in text
    assert "grid episodes per minute" in text
    assert "objective equal to the exact solver's on every uncapped world: yes" in text
    for goal in ("exact (8) on 100x100x10", "SC-MP step median", "grid episodes/min"):
        assert goal in text

    # A rerun replaces the planner section only, once.
    args = _parser().parse_args(["bench", "planner", "--quick", "--episodes", "0", "--jobs", "1",
                                 "--sizes", "5x5x3", "--out", str(out)])
    assert args.func(args) == 0
    text2 = out.read_text()
    assert text2.count("<!-- BEGIN planner -->") == 1 and "keep me" in text2
    assert "| 5x5x3 |" in text2 and "| 6x6x4 |" not in text2


def test_bench_planner_out_dash_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    args = _parser().parse_args(["bench", "planner", "--quick", "--episodes", "0", "--repeats", "1",
                                 "--sizes", "4x4x2", "--out", "-"])
    assert args.func(args) == 0
    assert list(tmp_path.iterdir()) == []
    assert "4x4x2" in capsys.readouterr().out


def test_heap_cap_is_reported_as_lower_bound():
    res = bench.bench_planner([(30, 30, 6)], repeats=2, cap=1e-9, episodes=0, jobs=1)
    sr = res["sizes"][0]
    assert sr.any_capped and sr.heap_skipped == 1  # capped once: the other repeat is skipped
    text = bench.render_text(res)
    assert "> " in text and ">= " in text
    assert len(sr.exact_s) == 2 and sr.step_s


def test_bad_options_are_user_errors(tmp_path):
    with pytest.raises(UserError):
        bench.parse_sizes("10x10")
    with pytest.raises(UserError):
        bench.parse_sizes("0x5x5")
    assert bench.parse_sizes("10x10x10, 50x50x10") == [(10, 10, 10), (50, 50, 10)]
    for extra in (["--repeats", "0"], ["--cap", "-1"], ["--jobs", "0"],
                  ["--out", str(tmp_path / "missing" / "B.md")]):
        args = _parser().parse_args(["bench", "planner", "--quick"] + extra)
        with pytest.raises(UserError):
            args.func(args)


def test_budget_is_1_2_manhattan():
    b = bench.budget_for((100, 100, 10))
    assert isinstance(b, TimeBudget)
    assert math.isclose(b.t_plan, 1.2 * 207)


def test_cli_main_runs_bench_if_all_subcommands_exist(tmp_path):
    try:
        from scmp_sim import cli
        cli.build_parser()
    except ImportError:
        pytest.skip("scmp_sim.cli cannot import every subcommand module yet")
    out = tmp_path / "B.md"
    rc = cli.main(["bench", "planner", "--quick", "--episodes", "0", "--repeats", "1",
                   "--sizes", "4x4x2", "--out", str(out)])
    assert rc == 0 and "| 4x4x2 |" in out.read_text()
    assert cli.main(["bench", "planner", "--quick", "--sizes", "bad"]) == 2
