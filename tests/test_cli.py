"""The scmp-sim command line, run as a user would: a real subprocess, real files."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from cli_helpers import run

ROOT = Path(__file__).resolve().parents[1]


GOOD = """
[grid]
shape = [12, 5, 3]
start = [0, 2, 1]
goal = [11, 2, 1]
[[regions]]
centre = [6, 2, 1]
class = "sparse"
[budget]
t_b = {t_b}
[sensing]
view_radius = 4
"""


def write(tmp_path: Path, text: str, name: str = "m.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_plan_default_world_all_planners(tmp_path):
    out = tmp_path / "r.json"
    r = run("plan", "--planner", "all", "--json", str(out))
    assert r.returncode == 0, r.stderr
    for name in ("SC-MP", "PP", "SC", "EXACT", "EXACT-NOCAM"):
        assert f"\n{name}: reached" in r.stdout
    doc = json.loads(out.read_text())
    assert {d["planner"] for d in doc["results"]} == {"SC-MP", "PP", "SC", "EXACT", "EXACT-NOCAM"}
    for d in doc["results"]:
        assert d["path"][0] == [0, 0, 0] and d["path"][-1] == [49, 49, 0]
        assert d["steps"] == len(d["path"]) - 1 <= 130


def test_plan_shipped_worlds_show_detour_and_reconfiguration():
    r = run("plan", str(ROOT / "worlds/grid_detour.toml"), "--planner", "SC-MP,PP")
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("  PR 0.000") == 2  # both detour around the block, risk-free
    r = run("plan", str(ROOT / "worlds/grid_tight.toml"), "--planner", "SC-MP,PP")
    assert r.returncode == 0, r.stderr
    blocks = r.stdout.split("\n\n")
    scmp = next(b for b in blocks if b.startswith("SC-MP"))
    pp = next(b for b in blocks if b.startswith("PP"))
    pr = lambda b: float(b.split("PR ")[1].split()[0])  # noqa: E731
    assert ")*" in scmp and ")*" not in pp
    assert pr(scmp) < pr(pp)


@pytest.mark.parametrize("text, needle", [
    ("[grid\nshape = [3,3,3]", "not valid TOML"),
    ("[budget]\nt_b = 3", "missing [grid]"),
    ("[grid]\nshape = [3, 3]", "grid.shape"),
    ("[grid]\nshape = [3,3,3]\nstart = [0,0,0]\nobstacles = [[0,0,0]]", "start (0, 0, 0) is inside an obstacle"),
    ("[grid]\nshape = [3,3,3]\ngoal = [2,2,2]\nobstacles = [[2,2,2]]", "goal (2, 2, 2) is inside an obstacle"),
    ("[grid]\nshape = [3,3,3]\nstart = [5,0,0]", "outside the grid"),
    ("[grid]\nshape = [3,3,3]\n[risk_classes.sparse]\nh = 8\nr_low = -1\nr_high = 2", "radii must be >= 0"),
    ("[grid]\nshape = [3,3,3]\n[risk_classes.sparse]\nh = 8\nr_low = 1\nr_high = 0.5", "r_high"),
    ("[grid]\nshape = [3,3,3]\n[camera]\nmodes = [{name = 'a', ws = nan}]", "ws must be in (0, 1]"),
    ("[grid]\nshape = [3,3,3]\n[camera]\nmodes = [{name = 'a', ws = 0}]", "ws must be in (0, 1]"),
    ("[grid]\nshape = [3,3,3]\n[camera]\nmodes = [{name = 'a', ws = -0.5}]", "ws must be in (0, 1]"),
    ("[grid]\nshape = [3,3,3]\n[budget]\nt_b = 2", "impossible mission: infeasible (budget too small)"),
    ("[grid]\nshape = [3,3,3]\n[budget]\nt_b = -4", "T_b must be >= 0"),
    ("[grid]\nshape = [3,3,3]\n[budget]\nt_b = 8\neta = 0.5", "eta must be >= 1"),
    ("[grid]\nshape = [3,3,3]\nobstacle_boxes = [[0,1,0,2,1,2]]", "goal unreachable"),
    ("[grid]\nshape = [3,3,3]\n[[regions]]\ncentre = [1,1,1]\nclass = 'villa'", "is not one of"),
    ("[grid]\nshape = [3,3,3]\n[sensing]\nview_radius = -1", "view_radius must be >= 0"),
])
def test_plan_bad_input_is_one_line(tmp_path, text, needle):
    p = write(tmp_path, text)
    r = run("plan", str(p))
    assert r.returncode == 2
    assert r.stdout == "" or "Traceback" not in r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("scmp-sim: error:") and needle in lines[0], lines[0]
    assert "Traceback" not in r.stderr


def test_plan_missing_file_and_unknown_planner(tmp_path):
    r = run("plan", str(tmp_path / "nope.toml"))
    assert r.returncode == 2 and "no world" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run("plan", str(write(tmp_path, GOOD.format(t_b=16))), "--planner", "ASTAR")
    assert r.returncode == 2 and "unknown planner 'ASTAR'" in r.stderr


def test_experiment_writes_csv_json_and_paper_table(tmp_path):
    out = tmp_path / "t2"
    r = run("experiment", "table2", "--runs", "6", "--jobs", "2", "--seed", "3", "--no-progress", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "Table II" in r.stdout and "44.1" in r.stdout  # the paper's SC-MP camera figure beside ours
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert len(rows) == 2 * 6 * 4  # 2 budgets x 6 worlds x 4 planners
    assert {r["planner"] for r in rows} == {"SC", "PP", "SC-MP", "EXACT"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["runs"] == 6 and len(summary["summary"]) == 8
    for s in summary["summary"]:
        assert 0.0 <= s["reconfiguration_rate"] <= 1.0 and s["worlds"] == 6
        assert s["reached"] == 1.0
    # Same seed, one job: identical episodes (seeded, order independent of parallelism).
    out2 = tmp_path / "t2b"
    r2 = run("experiment", "table2", "--runs", "6", "--jobs", "1", "--seed", "3", "--no-progress", "--out", str(out2))
    assert r2.returncode == 0
    a = [(r["world"], r["planner"], r["t_b"], r["risk"], r["steps"]) for r in rows]
    rows2 = csv.DictReader(open(out2 / "episodes.csv"))
    b = [(r["world"], r["planner"], r["t_b"], r["risk"], r["steps"]) for r in rows2]
    assert a == b


@pytest.mark.slow
def test_experiment_fig3_draws_png(tmp_path):
    out = tmp_path / "f3"
    r = run("experiment", "fig3", "--runs", "3", "--no-progress", "--out", str(out), "--planners", "SC,PP,SC-MP")
    assert r.returncode == 0, r.stderr
    png = out / "fig3.png"
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_experiment_bad_options(tmp_path):
    r = run("experiment", "table1", "--runs", "0", "--out", str(tmp_path))
    assert r.returncode == 2 and "--runs must be >= 1" in r.stderr
    r = run("experiment", "table1", "--runs", "1", "--planners", "SC,XX", "--out", str(tmp_path))
    assert r.returncode == 2 and "unknown planner" in r.stderr
