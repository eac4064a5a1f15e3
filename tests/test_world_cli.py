"""`scmp-sim world ...` and `scmp-sim plan WORLD` as a user runs them: subprocesses, real files."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("SCMP_DATA_DIR", ROOT.parent / "shared" / "data"))
needs_portland = pytest.mark.skipif(not (DATA / "portland" / "1n2e34a.osm").is_file(),
                                    reason=f"Portland OSM files not found under {DATA} (set SCMP_DATA_DIR)")


def run(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    e = {**os.environ, **(env or {})}
    return subprocess.run([sys.executable, "-m", "scmp_sim", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=600, env=e)


def test_every_shipped_world_loads(tmp_path):
    names = sorted(p.stem for p in (ROOT / "worlds").glob("*.toml"))
    for required in ("random-10", "synthetic-50", "synthetic-100", "portland-gateway-50", "portland-gateway-100",
                     "field-10m"):
        assert required in names
    from test_world_fields import write_assessor_data  # the worked example's data file is written by the tests

    write_assessor_data(tmp_path / "data")
    for n in names:
        if n.startswith("portland") and not (DATA / "portland").is_dir():
            continue
        ddir = tmp_path / "data" if n == "assessor-example" else DATA
        r = run("world", "info", n, "--data-dir", str(ddir))
        assert r.returncode == 0, (n, r.stderr)
        assert "mission: start" in r.stdout


def test_world_info_synthetic_reports_classes_and_lambdas():
    r = run("world", "info", "synthetic-50")
    assert r.returncode == 0, r.stderr
    assert "(synthetic)" in r.stdout and "lambda_o" in r.stdout and "lambda_p" in r.stdout
    for c in ("sparse", "medium", "dense", "obstacle", "ignored"):
        assert f"  {c}" in r.stdout
    assert "footprint < 30 m2" in r.stdout


def test_world_map_writes_png(tmp_path):
    out = tmp_path / "m.png"
    r = run("world", "map", "random-10", "-o", str(out), "--path")
    assert r.returncode == 0, r.stderr
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_world_build_then_cache_hit(tmp_path):
    env = {"SCMP_CACHE_DIR": str(tmp_path)}
    r1 = run("world", "build", "synthetic-50", env=env)
    assert r1.returncode == 0 and "built and cached" in r1.stdout, r1.stderr
    r2 = run("world", "build", "synthetic-50", env=env)
    assert r2.returncode == 0 and "from the cache" in r2.stdout
    objs = list(tmp_path.rglob("*.obj"))
    assert {p.stem for p in objs} >= {"sparse", "dense", "obstacle"}
    r3 = run("world", "build", "grid_tight")
    assert r3.returncode == 2 and "pure grid world" in r3.stderr


def test_plan_on_world_names_prints_reference_and_exact():
    r = run("plan", "field-10m", "--planner", "SC-MP,SC", "--gps")
    assert r.returncode == 0, r.stderr
    assert "reference path" in r.stdout and "exact path" in r.stdout and "reference waypoints (lat, lon, alt m)" in r.stdout
    assert "SC-MP: reached" in r.stdout


def test_world_errors_are_one_line(tmp_path):
    r = run("world", "info", "no-such-world")
    assert r.returncode == 2 and "no world 'no-such-world'" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    env = {k: v for k, v in os.environ.items() if k != "SCMP_DATA_DIR"}
    r = subprocess.run([sys.executable, "-m", "scmp_sim", "world", "info", "portland-gateway-50"], capture_output=True,
                       text=True, cwd=ROOT, env=env, timeout=120)
    assert r.returncode == 2 and "pass --data-dir DIR or set SCMP_DATA_DIR" in r.stderr
    bad = tmp_path / "w.toml"
    bad.write_text('[source]\nkind = "boxes"\n[[source.boxes]]\nmin = [0, 0]\nmax = [20, 20]\nheight = 9\n'
                   'class = "dense"\n[grid]\nshape = [5, 5, 2]\norigin = [0.0, 0.0]\nstart = [1, 1, 0]\n')
    r = run("plan", str(bad))
    assert r.returncode == 2 and "start (1, 1, 0) is inside building box/0" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("name, needle", [("start_in_building", "start (1, 1, 0) is inside building box/0"),
                                           ("goal_in_building", "goal (0, 1, 0) is inside building box/0")])
def test_bad_world_files_in_corpus(name, needle):
    path = ROOT / "tests" / "data" / "bad" / f"{name}.toml"
    r = run("plan", str(path))
    assert r.returncode == 2 and needle in r.stderr and str(path) in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    # `world info` still describes the world, marks the endpoint and says what to do instead (exit 1)
    r = run("world", "info", str(path))
    assert r.returncode == 1, r.stderr
    what = name.split("_")[0]
    assert f"{what} " in r.stdout and "(NOT FREE)" in r.stdout and "occupied cells" in r.stdout
    marked = [line for line in r.stdout.splitlines() if line.startswith("  NOT FREE: ")]
    assert len(marked) == 1 and needle in marked[0] and f"set grid.{what} = [" in marked[0], r.stdout
    assert r.stderr.startswith("scmp-sim: warning: ") and needle in r.stderr and "Traceback" not in r.stderr


@needs_portland
def test_portland_world_info_and_plan():
    r = run("world", "info", "portland-gateway-100", "--data-dir", str(DATA))
    assert r.returncode == 0, r.stderr
    assert "grid (100, 100, 10)" in r.stdout and "lambda_o" in r.stdout
    r = run("plan", "portland-gateway-50", "--data-dir", str(DATA), "--planner", "SC-MP")
    assert r.returncode == 0, r.stderr
    assert "SC-MP: reached" in r.stdout


def test_world_info_and_map_mark_a_grid_world_start_in_an_obstacle(tmp_path):
    w = tmp_path / "g.toml"
    w.write_text("[grid]\nshape = [4, 4, 2]\nstart = [0, 0, 0]\ngoal = [3, 3, 1]\nobstacle_boxes = [[0, 0, 0, 1, 1, 0]]\n")
    r = run("world", "info", str(w))
    assert r.returncode == 1, r.stderr
    assert "mission: start (0, 0, 0) (NOT FREE) goal (3, 3, 1)" in r.stdout and "4 obstacle cells" in r.stdout
    want = ("start (0, 0, 0) is inside an obstacle: grid.obstacle_boxes[0] [0, 0, 0, 1, 1, 0] holds it; nearest free "
            "cell (0, 2, 0) on the same layer: set grid.start = [0, 2, 0]")
    assert f"  NOT FREE: {want}" in r.stdout
    assert r.stderr.strip() == f"scmp-sim: warning: {w}: the mission cannot fly: {want}"
    r = run("plan", str(w))
    assert r.returncode == 2 and r.stderr.strip() == f"scmp-sim: error: {w}: {want}"
    out = tmp_path / "m.png"
    r = run("world", "map", str(w), "-o", str(out), "--path")
    assert r.returncode == 1 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "no reference path drawn: the start is not free" in r.stderr and "Traceback" not in r.stderr


def test_map_crosses_out_a_partly_covered_start_and_rings_the_free_cell():
    from scmp_sim.cli.world import draw_map
    from scmp_sim.world.city import WorldDataError
    from scmp_sim.world.scenario import scenario_from_dict

    doc = {"source": {"kind": "boxes", "boxes": [{"min": [0.0, 0.0], "max": [4.5, 10.0], "height": 9.0},
                                                 {"min": [20.0, 20.0], "max": [30.0, 30.0], "height": 9.0,
                                                  "class": "sparse"}]},
           "grid": {"cell_size": 10.0, "shape": [5, 5, 2], "origin": [0.0, 0.0], "start": [0, 0, 0], "goal": [4, 4, 0]}}
    with pytest.raises(WorldDataError, match=r"covers 45 m2 \(45 %\) of the 100 m2 cell but not its centre"):
        scenario_from_dict(doc, "p", "<p>", None)
    sc = scenario_from_dict(doc, "p", "<p>", None, check_endpoints=False)
    [b] = sc.blocked_endpoints
    assert (b.what, b.cell, b.nearest_free) == ("start", (0, 0, 0), (0, 1, 0))
    assert sc.grid.cell_cover((0, 0, 0)) == [(0, pytest.approx(45.0), False)]
    assert sc.mission.describe_only
    fig = draw_map(sc)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "start (0, 0, 0) NOT FREE" in labels and "nearest free cell (0, 1, 0)" in labels
