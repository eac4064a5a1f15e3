"""`scmp-sim run`: outputs, bad input as one line, a SIGKILLed run leaves a parseable log."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scmp_sim.cli import main
from scmp_sim.outputs.flightlog import read_log

REPO = Path(__file__).resolve().parents[1]


def _env(tmp_path):
    env = dict(os.environ)
    env.setdefault("SCMP_CACHE_DIR", str(tmp_path / "cache"))
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_run_writes_its_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["run", "random-10", "--perception", "oracle", "--planner", "pp", "--out", str(out),
               "--no-progress", "--no-html", "--no-video", "--cache-dir", str(tmp_path / "cache")])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    for f in ("flight_log.jsonl", "summary.json", "privacy_report.json", "privacy_report.html"):
        assert (out / f).is_file(), f
    s = json.loads((out / "summary.json").read_text())
    for k in ("planner", "world", "seed", "pr", "completion_time_s", "intrusion_rate", "exposure_rate",
              "reconfigurations", "replans", "crashed", "wall_time_s", "realtime_factor"):
        assert k in s, k
    assert s["planner"] == "PP" and s["world"] == "random-10" and s["status"] == "goal"
    log = read_log(out / "flight_log.jsonl")
    assert log.bad_lines == 0 and log.records[-1]["summary"] == s
    assert "GOAL" in cap.out and "PR" in cap.out and str(out) in cap.out
    # a second run into the same directory is refused (nothing already written is lost) ...
    rc = main(["run", "random-10", "--perception", "oracle", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("scmp-sim: error:") and "--force" in err and len(err.splitlines()) == 1
    assert json.loads((out / "summary.json").read_text()) == s


BAD = [
    (["run", "random-10", "--planner", "astar"], "unknown planner"),
    (["run", "random-10", "--perception", "lidar"], "--perception"),
    (["run", "no-such-world"], "no world"),
    (["run", "grid_detour", "--perception", "oracle"], "no city"),
    (["run", "random-10", "--exploration-rate", "2"], "--exploration-rate"),
    (["run", "random-10", "--meshcat", "--headless"], "exclude"),
    (["run", "random-10", "--control-hz", "7"], "--control-hz"),
    (["run", "random-10", "--html", "/no/such/dir/v.html"], "--html"),
    (["run", "random-10", "--weights", "/no/such/weights.pt"], "weights"),
    (["run", "random-10", "--pose-hz", "0"], "--pose-hz"),
]


@pytest.mark.parametrize("argv,needle", BAD, ids=[b[1] for b in BAD])
def test_bad_input_is_one_line(argv, needle, tmp_path, capsys):
    rc = main(argv + ["--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    err = [e for e in err if not e.startswith("pybullet build time")]
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("scmp-sim: error:") and needle in err[0], err


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("keep me")
    rc = main(["run", "random-10", "--perception", "oracle", "--out", str(f)])
    assert rc == 2 and "not a directory" in capsys.readouterr().err
    assert f.read_text() == "keep me"


def test_sigkilled_run_leaves_a_parseable_log(tmp_path):
    out = tmp_path / "killed"
    log = out / "flight_log.jsonl"
    p = subprocess.Popen([sys.executable, "-m", "scmp_sim.cli", "run", "random-10", "--perception", "yolo",
                          "--out", str(out), "--no-progress", "--no-html", "--no-video"],
                         env=_env(tmp_path), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        end = time.time() + 120
        n = 0
        while time.time() < end:       # wait for the flight to be under way: step records in the log
            if log.exists():
                n = sum(1 for line in log.read_bytes().splitlines() if b'"kind":"step"' in line)
                if n >= 3:
                    break
            if p.poll() is not None:
                break
            time.sleep(0.05)
        assert p.poll() is None, "the run ended before it could be killed"
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == -signal.SIGKILL
    lines = log.read_bytes().splitlines()
    assert len(lines) > 5
    recs = [json.loads(line) for line in lines]       # every line parses
    kinds = [r["kind"] for r in recs]
    assert kinds[0] == "run_started" and "step" in kinds and "run_ended" not in kinds
    assert not (out / "summary.json").exists()


def test_bench_sil_writes_its_section(tmp_path, capsys):
    md = tmp_path / "B.md"
    md.write_text("# Benchmarks\n\n<!-- BEGIN sim -->\nkept\n<!-- END sim -->\n")
    rc = main(["bench", "sil", "--world", "random-10", "--perception", "oracle", "--out", str(md),
               "--cache-dir", str(tmp_path / "cache")])
    assert rc == 0
    text = md.read_text()
    assert "kept" in text and "<!-- BEGIN sil -->" in text and "Real-time factor" in text
    assert "status **goal**" in text
    rc = main(["bench", "sil", "--planner", "astar", "--out", "-"])
    assert rc == 2 and "unknown planner" in capsys.readouterr().err


def test_experiment_sim_pairs_missions_with_grid_episodes(tmp_path, capsys):
    out = tmp_path / "ex"
    rc = main(["experiment", "table2", "--sim", "--runs", "1", "--planners", "SC-MP", "--out", str(out),
               "--no-progress", "--cache-dir", str(tmp_path / "cache")])
    assert rc == 0
    rows = (out / "episodes.csv").read_text().splitlines()
    assert len(rows) == 3 and "grid" in rows[1] + rows[2] and "sim" in rows[1] + rows[2]
    s = json.loads((out / "summary.json").read_text())["summary"]
    grid = next(r for r in s if r["mode"] == "grid")
    sim = next(r for r in s if r["mode"] == "sim")
    assert sim["risk"] == pytest.approx(grid["risk"])        # the oracle flies the grid episode exactly
    assert "PR grid" in capsys.readouterr().out
    for argv, needle in ((["--worlds", "grid_detour"], "no city"), (["--perception", "lidar"], "--perception"),
                         (["--coupling", "maybe"], "--coupling"), (["--conditions", "3"], "--conditions")):
        rc = main(["experiment", "table2", "--sim", "--out", str(out), "--no-progress", *argv])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and needle in err and len(err.splitlines()) == 1, err
    rc = main(["experiment", "table2", "--worlds", "random-10", "--out", str(out)])
    assert rc == 2 and "--sim" in capsys.readouterr().err


def test_output_paths_under_out_are_created(tmp_path, capsys):
    # issue 14: `--out DIR --html DIR/run.html` was refused ("directory DIR does not exist") although
    # --out names that very directory; nested directories under --out are made too
    out = tmp_path / "fresh"
    html, video = out / "run.html", out / "sub" / "deeper" / "x.mp4"
    rc = main(["run", "random-10", "--perception", "oracle", "--planner", "pp", "--out", str(out),
               "--html", str(html), "--record", str(video), "--no-progress", "--cache-dir", str(tmp_path / "cache")])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert json.loads((out / "summary.json").read_text())["status"] == "goal"
    assert html.read_text().lstrip().startswith("<!DOCTYPE html>")
    assert video.read_bytes()[4:8] == b"ftyp" and video.stat().st_size > 10_000     # an MP4 with frames
    assert "run.html" in cap.out and "x.mp4" in cap.out                             # listed as outputs


@pytest.mark.parametrize("flag", ["--html", "--record"])
def test_output_path_outside_out_needs_its_directory(flag, tmp_path, capsys):
    out = tmp_path / "o"
    missing = tmp_path / "missing" / "x.out"
    rc = main(["run", "random-10", "--perception", "oracle", "--out", str(out), flag, str(missing), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and flag in err[0] and str(missing.parent) in err[0], err
    assert not out.exists() and not missing.parent.exists()          # refused before anything flew or was made
    # under --out, a file where a directory must go is one line too, before the flight
    (out).mkdir()
    (out / "f").write_text("keep me")
    rc = main(["run", "random-10", "--perception", "oracle", "--out", str(out), flag, str(out / "f" / "x.out"),
               "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and flag in err[0] and "Traceback" not in err[0], err
    assert not (out / "flight_log.jsonl").exists() and (out / "f").read_text() == "keep me"


def test_interrupted_run_keeps_what_it_wrote(tmp_path):
    # Ctrl-C in flight: exit 130, and the output folder the run made keeps its flight log (only a run
    # that fails before writing anything takes its folder back: tests/test_bad_input_corpus.py)
    out = tmp_path / "made" / "here"
    log = out / "flight_log.jsonl"
    p = subprocess.Popen([sys.executable, "-m", "scmp_sim.cli", "run", "random-10", "--perception", "oracle",
                          "--out", str(out), "--no-progress", "--no-html", "--no-video"],
                         env=_env(tmp_path), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        end = time.time() + 120
        while time.time() < end and p.poll() is None:
            if log.exists() and log.read_bytes().count(b'"kind":"step"') >= 2:
                break
            time.sleep(0.02)
        assert p.poll() is None, "the run ended before it could be interrupted"
        os.kill(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert "scmp-sim: interrupted" in err and "Traceback" not in err
    kinds = [json.loads(line)["kind"] for line in log.read_bytes().splitlines()]
    assert kinds[0] == "run_started" and "step" in kinds


def test_made_dirs_takes_back_only_empty_folders_it_made(tmp_path):
    from scmp_sim.outputs.files import MadeDirs, pick_out_dir

    before = tmp_path / "was-here"
    before.mkdir()
    made = MadeDirs()
    d = pick_out_dir(str(before / "a" / "b"), "x", False, made)
    assert d.is_dir() and made.made == [before / "a", before / "a" / "b"]
    (before / "a" / "keep.txt").write_text("written")
    assert made.discard_empty() == [before / "a" / "b"]          # b was empty; a holds a file
    assert (before / "a" / "keep.txt").read_text() == "written" and before.is_dir()
    made2 = MadeDirs()
    pick_out_dir(str(before), "x", False, made2)                  # it existed: nothing to take back
    assert made2.made == [] and made2.discard_empty() == [] and before.is_dir()
