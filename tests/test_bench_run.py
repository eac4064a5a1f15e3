"""`scmp-sim bench run` end to end in quick mode (3 planning steps): both code paths measured in
fresh processes, the same mission, the section written beside another bench's."""

from __future__ import annotations

from cli_helpers import run


def test_bench_run_quick_measures_both_code_paths(tmp_path):
    out = tmp_path / "B.md"
    out.write_text("# Benchmarks\n\n<!-- BEGIN planner -->\nkeep me\n<!-- END planner -->\n")
    r = run("bench", "run", "--quick", "--out", str(out))
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert "keep me" in text and text.count("<!-- BEGIN run -->") == 1 and "<!-- END run -->" in text
    assert "## The main job (scmp-sim run)" in text and "- machine: " in text
    assert "| | previous | current | |" in text
    assert "Same mission in every run, the command's included (status, steps, flown cells, PR, frames, " \
           "detections): **yes**" in text
    assert "3 steps" in text
    for row in ("| first planning step |", "| interpreter + imports |", "| detector load |", "| vehicle |",
                "| renderer start |", "| flying |", "| camera frames |", "| perception |", "| planning |",
                "| video |", "| ... of which the chase view |", "| HTML view (collecting) |"):
        assert row in text, row
    # the previous path writes 10 fps from 5 Hz poses (each picture twice); this one the pose rate
    assert "| video frame rate | 10 fps | 5 fps |" in text
    # ... and 640x360 with the chase view rendered at its panel's size; this one 1280x720 with
    # the chase view rendered at half its 640x720 panel each way
    assert "| video frame size | 640x360 | 1280x720 |" in text
    assert "| chase view rendered at | 320x360 | 320x360 |" in text
    enc = next(ln for ln in text.splitlines() if ln.startswith("| video encoder (ffmpeg), CPU |")).split("|")
    assert all(float(c.strip().rstrip(" s")) > 0 for c in enc[2:4])
    frames = next(ln for ln in text.splitlines() if ln.startswith("| video frames written |")).split("|")
    renders = next(ln for ln in text.splitlines() if ln.startswith("| chase renders |")).split("|")
    prev_frames, cur_frames = int(frames[2]), int(frames[3])
    prev_renders, cur_renders = int(renders[2]), int(renders[3])
    assert cur_frames == cur_renders and abs(prev_frames - 2 * prev_renders) <= 2


def test_bench_run_bad_options_are_one_line(tmp_path):
    r = run("bench", "run", "--quick", "--repeats", "0", "--out", "-")
    assert r.returncode == 2 and "--repeats must be >= 1" in r.stderr and "Traceback" not in r.stderr
    r = run("bench", "run", "--quick", "--out", str(tmp_path / "missing" / "B.md"))
    assert r.returncode == 2 and "does not exist" in r.stderr and "Traceback" not in r.stderr
