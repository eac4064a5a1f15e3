"""`scmp-sim perception ...` end to end on a tiny rendered data set, and the shipped weights."""

from __future__ import annotations

from pathlib import Path

import pytest

from cli_helpers import run

ROOT = Path(__file__).resolve().parents[1]
WEIGHTS = ROOT / "perception" / "weights" / "buildings.pt"


@pytest.mark.slow
def test_dataset_train_eval_detect_round_trip(tmp_path):
    env = {"SCMP_CACHE_DIR": str(tmp_path / "cache")}
    data = tmp_path / "data"
    r = run("perception", "dataset", "--out", str(data), "--images", "6", "--size", "128",
            "--sources", "synthetic:0", "--no-progress", env=env)
    assert r.returncode == 0, r.stderr
    r = run("perception", "dataset", "--out", str(data), "--split", "val", "--images", "3", "--size", "128",
            "--sources", "synthetic:100", "--no-progress", env=env)
    assert r.returncode == 0, r.stderr
    assert (data / "dataset.yaml").read_text().count("val") >= 1
    run_dir = tmp_path / "run"
    r = run("perception", "train", str(data), "--out", str(run_dir), "--epochs", "1", "--batch", "3",
            "--size", "128", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "trained 1 epochs" in r.stdout and (run_dir / "last.pt").is_file()
    r = run("perception", "train", str(data), "--out", str(run_dir), "--epochs", "2", "--batch", "3",
            "--size", "128", "--no-progress", "--resume")
    assert r.returncode == 0, r.stderr
    assert "trained 2 epochs" in r.stdout
    weights = next(p for p in (run_dir / "best.pt", run_dir / "last.pt") if p.is_file())
    r = run("perception", "eval", str(data), "--weights", str(weights), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "mAP@0.5" in r.stdout and "mAP@0.5:0.95" in r.stdout
    img = next((data / "images" / "val").glob("*.jpg"))
    out = tmp_path / "boxes.png"
    r = run("perception", "detect", str(img), "--weights", str(weights), "-o", str(out), "--conf", "0.01")
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_weights_and_images_are_one_line(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a weights file at all")
    img = tmp_path / "x.png"
    img.write_bytes(b"garbage")
    r = run("perception", "detect", str(img), "--weights", str(bad))
    assert r.returncode == 2 and "not an image file" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    import numpy as np
    import cv2
    cv2.imwrite(str(img), np.zeros((64, 64, 3), np.uint8))
    r = run("perception", "detect", str(img), "--weights", str(bad))
    assert r.returncode == 2 and str(bad) in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "Traceback" not in r.stderr
    # calibrate: a bad target, a bad weights file, a missing data set: one line each, nothing written
    out = tmp_path / "cal.pt"
    for args, says in ((["--recall", "1.5"], "--recall"), (["--weights", str(bad)], str(bad)),
                       (["--weights", str(WEIGHTS)], "no such data set")):
        r = run("perception", "calibrate", str(tmp_path / "nowhere"), "--out", str(out), "--no-progress", *args)
        assert r.returncode == 2 and says in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "Traceback" not in r.stderr and not out.exists()


def test_shipped_weights_load_and_detect():
    if not WEIGHTS.is_file():
        pytest.fail(f"shipped weights missing: {WEIGHTS}")
    from perception.detector import Detector

    det = Detector(WEIGHTS)
    assert det.names == ("sparse", "medium", "dense", "commercial")
    assert WEIGHTS.stat().st_size <= 10 * 1024 * 1024
    import numpy as np
    assert isinstance(det.detect(np.zeros((416, 416, 3), np.uint8)), list)
    card = WEIGHTS.with_name("MODEL_CARD.md")
    assert card.is_file() and "mAP@0.5" in card.read_text()
