"""`scmp-sim bench sim` and `bench world` run end to end (tiny settings) and write their sections."""

from __future__ import annotations

from cli_helpers import run


def test_bench_sim_and_world_write_their_sections(tmp_path):
    out = tmp_path / "B.md"
    out.write_text("# Benchmarks\n\n<!-- BEGIN planner -->\nkeep me\n<!-- END planner -->\n")
    env = {"SCMP_CACHE_DIR": str(tmp_path / "cache")}
    r = run("bench", "sim", "--world", "synthetic-50", "--seconds", "1", "--frames", "1", "--out", str(out), env=env)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert "keep me" in text and "## Simulator" in text and "controller at 240 Hz" in text
    assert "| tiny |" in text
    r = run("bench", "world", "--world", "synthetic-50", "--repeats", "1", "--out", str(out), env=env)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert "## World import, grid and meshes" in text and "| cached |" in text and "## Simulator" in text
    r = run("bench", "sim", "--frames", "0", "--out", "-")
    assert r.returncode == 2 and "--frames must be >= 1" in r.stderr
