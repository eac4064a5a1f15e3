"""`scmp-sim bench stencils` runs end to end on a small synthetic world and writes its section."""

from __future__ import annotations

import re
from pathlib import Path

from cli_helpers import run

ROOT = Path(__file__).resolve().parents[1]

# A 200 m synthetic city on 20x20x5 cells: a few dozen residential regions, no data needed.
WORLD = """\
name = "stencils-bench-test"
description = "a small synthetic city for the stencils bench test"
[source]
kind = "synthetic"
seed = 4
size_m = [200, 200]
[grid]
cell_size = 10.0
shape = [20, 20, 5]
origin = [0.0, 0.0]
start = [0, 0, 0]
goal = [19, 19, 0]
[mission]
delta = 0.125
view_radius = 3
exploration_rate = 0.5
seed = 0
"""


def test_bench_stencils_writes_its_section_and_rows(tmp_path):
    world = tmp_path / "w.toml"
    world.write_text(WORLD)
    out = tmp_path / "B.md"
    out.write_text("# Benchmarks\n\n<!-- BEGIN planner -->\nkeep me\n<!-- END planner -->\n")
    env = {"SCMP_CACHE_DIR": str(tmp_path / "cache")}
    r = run("bench", "stencils", "--world", str(world), "--quick", "--pairs", "3000", "--out", str(out), env=env)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert "keep me" in text
    i, j = text.index("<!-- BEGIN stencils -->"), text.index("<!-- END stencils -->")
    sec = text[i:j]
    assert "## Camera risk model: stencils, planner, ray test" in sec
    for row in ("| stencils, cold (", "| stencils from the cache |", "| private areas alone",
                "| scenario load, sphere model |", "| scenario load, camera model, empty stencil cache",
                "| scenario load, camera model, stencils from the cache |", "| sphere |", "| camera |",
                "| numba march on the 0.5 m height map", "| numba march, 1 thread |"):
        assert row in sec, row
    # the camera model's stencils were really built and planned on: a non-zero table, a finished episode
    m = re.search(r"stencils: ([\d,]+) \(region, cell\) entries", sec)
    assert m and int(m.group(1).replace(",", "")) > 0
    assert re.search(r"\| camera \| [\d.]+ (us|ms) \(.*\) \| (reached|[a-z-]+) \|", sec)
    assert "Cache entry equal to a cold build: yes." in sec
    m = re.search(r"([\d,]+) \(ground point, camera cell\) pairs", sec)
    assert m and 0 < int(m.group(1).replace(",", "")) <= 3000
    try:
        import embreex  # noqa: F401
    except ImportError:
        assert "embreex is not installed" in sec
    else:
        m = re.search(r"between the height map and the meshes: \*\*([\d.]+)%\*\*", sec)
        assert m and float(m.group(1)) > 90.0
    assert "n/a (world stencils-bench-test)" in sec  # the goals are portland-gateway-100's
    # the user's cache is left alone: the bench builds into a temporary folder
    assert not (tmp_path / "cache" / "stencils").exists()


def test_bench_stencils_out_dash_writes_nothing_and_bad_options_are_one_line(tmp_path):
    world = tmp_path / "w.toml"
    world.write_text(WORLD)
    before = {p.name: p.read_bytes() for p in ROOT.glob("*.md")}
    r = run("bench", "stencils", "--world", str(world), "--quick", "--pairs", "0", "--out", "-",
            env={"SCMP_CACHE_DIR": str(tmp_path / "cache")})
    assert r.returncode == 0, r.stderr
    assert "<!-- BEGIN stencils -->" in r.stdout and "wrote the" not in r.stdout
    assert {p.name: p.read_bytes() for p in ROOT.glob("*.md")} == before
    r = run("bench", "stencils", "--world", str(world), "--cold", "0", "--out", "-")
    assert r.returncode == 2 and "--cold must be >= 1" in r.stderr and "Traceback" not in r.stderr
    r = run("bench", "stencils", "--world", "no-such-world", "--quick", "--out", "-")
    assert r.returncode == 2 and "no world 'no-such-world'" in r.stderr and "Traceback" not in r.stderr
