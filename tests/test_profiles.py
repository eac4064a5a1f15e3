"""Evaluation profiles (scmp_sim/data/profiles.toml) and the experiments under them: --profile,
--set, the ablation, the pooled intrusion rate and the fixed world of the authors' code.

The planner-level behaviour of every choice is tested on hand-made worlds in test_choices.py;
here the experiment layer: that a profile reaches every episode, that the paper's episodes are
untouched, and that bad profiles and settings are one-line errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cli_helpers import run
from planner.choices import Choices
from scmp_sim.errors import UserError
from scmp_sim.experiments.conditions import table1_conditions, table2_conditions
from scmp_sim.experiments.grid import ratio_ci95, run_world, summarise
from scmp_sim.experiments.profiles import load_profiles, resolve
from scmp_sim.experiments.tasks import grid_tasks, run_grid_task

PLANNERS = ("SC", "PP", "SC-MP")


def test_the_shipped_profiles():
    profiles = load_profiles()
    assert set(profiles) >= {"paper", "paper-code"}
    assert profiles["paper"] == Choices() and profiles["paper"].key() == ""
    code = profiles["paper-code"]
    # every choice that the authors' code makes differently is set (fixed_map is the ablation's column)
    assert code.changed() == {
        "h": "3/2/1", "r_low": "0", "budget": "code", "objective": "per-step-free", "sense_in_privacy": "off",
        "trigger": "next", "segment_map": "true", "late_detour": "camera", "failed_segment": "skip",
        "loop_check": "on", "intrusion_cells": "interior", "intrusion_mean": "pooled", "replanning": "attempts"}
    # the summary-only choices do not change the episodes' ids
    assert "intrusion_mean" not in code.key() and "replanning" not in code.key()
    assert resolve("paper-code", "fixed_map=on,objective=per-step").fixed_map == 0
    assert resolve("paper-code", "fixed_map=on,objective=per-step").objective == "per-step"


def test_bad_profiles_and_settings_are_one_line(tmp_path):
    with pytest.raises(UserError, match="unknown profile 'paper-cod'"):
        resolve("paper-cod")
    with pytest.raises(UserError, match="--set: unknown choice 'objectiv'"):
        resolve("paper", "objectiv=per-step")
    with pytest.raises(UserError, match="choice trigger must be one of ahead, next"):
        resolve("paper", "trigger=soon")
    bad = tmp_path / "p.toml"
    bad.write_text("[mine]\nh = \"1/2\"\n")
    with pytest.raises(UserError, match="profile 'mine': choice h must be 3 impacts"):
        load_profiles(bad)
    bad.write_text("[mine\n")
    with pytest.raises(UserError, match="not valid TOML"):
        load_profiles(bad)
    for args, needle in ((("--profile", "nope"), "unknown profile 'nope'"),
                         (("--set", "budget=later"), "choice budget must be one of caption, code"),
                         (("--set", "h"), "name=value pairs")):
        r = run("experiment", "table1", "--runs", "1", "--out", str(tmp_path / "o"), *args)
        assert r.returncode == 2 and needle in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    r = run("experiment", "city", "--profile", "paper-code", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "--profile and --set are for" in r.stderr


def test_paper_code_reaches_every_episode():
    code = load_profiles()["paper-code"]
    tasks = grid_tasks(table1_conditions()[:2], 2, 0, PLANNERS, code)
    assert all(e.endswith("/" + code.key()) for t in tasks for e in t.episodes)
    rows = [r for t in tasks for r in run_grid_task(t.params)]
    assert {r["choices"] for r in rows} == {code.key()}
    # the code's budget: T_opt 36, T_plan 45 for Table I (d = 27)
    assert {(r["t_opt"], r["t_plan"]) for r in rows} == {(36, 45)}
    assert all(r["steps"] <= 45 for r in rows if r["reached"])
    paper = [r for t in grid_tasks(table1_conditions()[:2], 2, 0, PLANNERS) for r in run_grid_task(t.params)]
    assert "choices" not in paper[0] and [r["risk"] for r in paper] != [r["risk"] for r in rows]
    # Table II's columns: T_opt 30 and 36, T_plan 45 in both
    t2 = [r for t in grid_tasks(table2_conditions(), 1, 0, ("SC",), code) for r in run_grid_task(t.params)]
    assert sorted((r["t_b"], r["t_opt"], r["t_plan"]) for r in t2) == [(30, 30, 45), (36, 36, 45)]


def test_fixed_map_flies_one_world_with_new_priors():
    ch = Choices(fixed_map=0)
    group = table1_conditions()[0].group
    conds = [table1_conditions()[0]]
    a = run_world(0, group, 0, conds, ("SC",), ch)
    b = run_world(0, group, 1, conds, ("SC",), ch)
    c = run_world(0, group, 1, conds, ("SC",))
    assert a[0]["world_drawn"] == b[0]["world_drawn"] == 0 and a[0]["world"] == 0 and b[0]["world"] == 1
    assert a[0]["rejected_draws"] == b[0]["rejected_draws"]       # the same draw
    assert a[0]["risk"] != b[0]["risk"]                            # but another prior map
    assert b[0]["risk"] != c[0]["risk"]                            # world 1 of the group is another world


def test_pooled_intrusion_rate_and_its_ci():
    # two episodes: 1 intrusion in 2 moves, 6 in 10 -> pooled 7/12, the mean of rates (0.5 + 0.6) / 2
    r, half, n = ratio_ci95(np.array([1.0, 6.0]), np.array([2.0, 10.0]))
    assert n == 2 and r == pytest.approx(7 / 12)
    resid = np.array([1 - 7 / 12 * 2, 6 - 7 / 12 * 10])
    assert half == pytest.approx(1.96 * resid.std(ddof=1) / (math.sqrt(2) * 6.0))
    assert math.isnan(ratio_ci95(np.array([1.0]), np.array([2.0]))[1])
    rows = [dict(lambda_o=0.3, lambda_p=0.1, t_b=32, delta=0.125, view_radius=1, exploration_rate=0.3, planner="SC",
                 steps=s, intrusions=k, intrusion_rate=k / s, risk=0.0, reached=1.0) for s, k in ((2, 1), (10, 6))]
    s = summarise(rows)[0]
    assert s["intrusion_rate"] == pytest.approx(0.55) and s["intrusion_pooled"] == pytest.approx(7 / 12)


def test_table1_and_table2_under_paper_code_end_to_end(tmp_path):
    r = run("experiment", "table1", "--profile", "paper-code", "--runs", "2", "--no-progress",
            "--out", str(tmp_path / "t1"), "--planners", "SC,PP,SC-MP")
    assert r.returncode == 0, r.stderr
    assert "profile paper-code" in r.stdout and "intrusion pooled over episodes" in r.stdout
    assert "63.1" in r.stdout and "33.8" in r.stdout          # the paper's numbers beside ours
    meta = json.loads((tmp_path / "t1" / "summary.json").read_text())["meta"]
    assert meta["profile"] == "paper-code" and meta["choices"]["objective"] == "per-step-free"
    r = run("experiment", "table2", "--profile", "paper-code", "--set", "replanning=changed", "--runs", "2",
            "--no-progress", "--out", str(tmp_path / "t2"), "--planners", "SC,PP,SC-MP")
    assert r.returncode == 0, r.stderr
    assert "profile paper-code + replanning=changed" in r.stdout and "searched a segment" not in r.stdout
    assert "48.0" in r.stdout and "23.2" in r.stdout


def test_ablation_command_small(tmp_path):
    r = run("experiment", "ablation", "--runs", "2", "--no-progress", "--out", str(tmp_path / "a"))
    assert r.returncode == 0, r.stderr
    out = r.stdout
    for label in ("paper ", "paper-code ", "paper-code, world 0 only", "paper-code, world 4 only",
                  "paper + objective=per-step-free", "paper + objective=per-step ", "paper + segment_map=true",
                  "paper + fixed_map=0", "paper + intrusion_mean=pooled", "paper-code: (paper - ours)"):
        assert label in out, label
    assert "one choice at a time switched back" in out and "paper-code without trigger" in out
    assert "paper-code without replanning" not in out   # a Table II choice: nothing to switch in Table I
    meta = json.loads((tmp_path / "a" / "summary.json").read_text())["meta"]
    assert len(meta["variants"]) == 22 + 12
    # the pooled variant shares the paper's episodes, "without intrusion_mean" paper-code's: 32
    # distinct flight variants x 2 worlds x 6 cells x 3 planners
    assert meta["episodes"] == 32 * 2 * 6 * 3
    r = run("experiment", "ablation", "--profile", "paper", "--runs", "1", "--out", str(tmp_path / "b"))
    assert r.returncode == 2 and "runs every profile variant itself" in r.stderr


def test_table2_prints_the_replanning_rate_the_choice_names():
    from scmp_sim.experiments.tables import format_table2

    summary = [dict(lambda_o=0.2, lambda_p=0.1, t_b=tb, delta=0.125, view_radius=3, exploration_rate=0.5, planner="PP",
                    reconfiguration_rate=0.0, reconfiguration_rate_ci95=0.0, replanning_rate=0.111,
                    replanning_rate_ci95=0.01, replan_attempt_rate=0.777, replan_attempt_rate_ci95=0.02,
                    risk=1.0, risk_ci95=0.1, steps=30.0, steps_ci95=0.5, exposure_rate=0.1, exposure_rate_ci95=0.01,
                    reached=1.0, plan_time_mean_s=0.001) for tb in (30, 36)]
    changed = format_table2(summary, ("PP",))
    attempts = format_table2(summary, ("PP",), Choices(replanning="attempts"), "paper + replanning=attempts")
    row = lambda text: next(line for line in text.splitlines() if line.startswith("PP "))  # noqa: E731
    assert "11.1±1.0" in row(changed) and "77.7" not in row(changed)
    assert "77.7±2.0" in row(attempts) and "11.1" not in row(attempts)
    assert "replanning = steps that searched a segment" in attempts
