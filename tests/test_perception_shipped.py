"""The shipped detector on frames freshly rendered from the held-out world (the issue's goal).

Renders a small val split of portland-gateway-100 (real OSM buildings, never trained on; the
synthetic fallback cities when the Portland data is absent) with a seed no shipped split used,
and evaluates perception/weights/buildings.pt on it. The issue's goal: mAP@0.5 over the four
classes >= 0.90 and the recall of private regions (sparse, medium, dense boxes found by a
private-class detection at the operating threshold, the one the weights file carries) >= 0.95.
The frames' ignore regions (buildings visible but under the label rule) count as in
`scmp-sim perception eval` (a detection on one is neither a hit nor a false alarm).
"""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
WEIGHTS = ROOT / "perception" / "weights" / "buildings.pt"
FRAMES = 300
SEED = 20261212          # not a seed of the shipped train (0) or val (1, 2) splits


#: Measured on the shipped weights (model card): the 300 held-out Portland test frames (seed 1)
#: give mAP@0.5 0.926, private-region recall 0.962 at the file's threshold (0.24); the 300 frames
#: of this seed 0.921 and 0.954 (100 of them alone: 0.919, 0.949: +-0.006 on ~1,350 boxes, so the
#: goal is checked on 300). The floors catch a regression well before the goal would fail.
FLOOR_MAP50 = 0.88
FLOOR_PRIVATE_RECALL = 0.93
FLOOR_CLASS_AP50 = 0.80


@pytest.fixture(scope="module")
def fresh_eval(tmp_path_factory):
    torch = pytest.importorskip("torch")
    pytest.importorskip("pybullet")
    from perception.data import YoloDataset
    from perception.evaluate import evaluate_model
    from perception.weights import load_model, operating_conf
    from scmp_sim.datagen.dataset import generate_dataset

    tmp = tmp_path_factory.mktemp("fresh")
    st = generate_dataset(tmp / "ds", None, FRAMES, seed=SEED, split_name="val", progress=False, cache_dir=tmp / "meshes")
    assert st.total_boxes >= 8 * FRAMES, st.summary()
    prev = torch.get_num_threads()
    torch.set_num_threads(min(2, prev))
    try:
        model, wf = load_model(WEIGHTS)
        r = evaluate_model(model, wf.config, YoloDataset(tmp / "ds", "val", wf.config.img_size), conf=operating_conf(wf))
    finally:
        torch.set_num_threads(prev)
    print(f"\n{st.sources}: {st.images} frames, {st.total_boxes} boxes\n{r.summary()}")
    return r


@pytest.mark.slow
def test_shipped_weights_on_fresh_held_out_frames(fresh_eval):
    r = fresh_eval
    assert r.map50 >= FLOOR_MAP50, r.summary()
    assert r.private_recall >= FLOOR_PRIVATE_RECALL, r.summary()
    assert all(ap >= FLOOR_CLASS_AP50 for ap in r.ap50.values()), r.summary()       # every class is detected


@pytest.mark.slow
def test_shipped_weights_reach_the_issue_goal(fresh_eval):
    """mAP@0.5 >= 0.90 over the four classes; private regions found >= 95 % at the operating
    threshold (the one the weights file carries, chosen on another split)."""
    assert fresh_eval.map50 >= 0.90, fresh_eval.summary()
    assert fresh_eval.private_recall >= 0.95, fresh_eval.summary()
