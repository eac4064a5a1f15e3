"""The shipped detector on frames freshly rendered from the held-out world (the issue's goal),
and the colour-shortcut check.

Renders a small val split of portland-gateway-100 (real OSM buildings, never trained on; the
synthetic fallback cities when the Portland data is absent) in the city look with a seed no
shipped split used, and evaluates perception/weights/buildings.pt on it. Issue 16's goal,
mAP@0.5 over the four classes >= 0.85 and the recall of private regions (sparse, medium, dense
boxes found by a private-class detection at the operating threshold, the one the weights file
carries) >= 0.95, is not met by the shipped file (model card); the floors below guard what it
reaches. The frames' ignore regions (buildings visible but under the label rule) count
as in `scmp-sim perception eval` (a detection on one is neither a hit nor a false alarm).

The colour shortcut: the same frames rendered again with every building's colours taken from a
building of another class (`Appearance(colours="permuted")`: poses, light, ground and every
other draw the same), evaluated the same way: mAP@0.5 may differ by at most 0.02. A detector
that told classes by a palette would lose its classes here.
"""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: torch and the renderer (slow: not in .ci/run's second, portable pass).
pytestmark = pytest.mark.numerics
WEIGHTS = ROOT / "perception" / "weights" / "buildings.pt"
FRAMES = 300
SEED = 20261212          # not a seed of the shipped train (0) or val (1, 2) splits


#: Measured on the shipped weights (model card): the 300 held-out Portland test frames (seed 1)
#: give mAP@0.5 0.502, private-region recall 0.904 at the file's threshold (0.04); per class AP@0.5
#: sparse 0.821, medium 0.027, dense 0.471, commercial 0.690. Issue 16's goal (mAP@0.5 >= 0.85,
#: private recall >= 0.95) is NOT met (the model card says why); the floors catch a regression
#: of this file. Medium (duplexes, house-sized) gets no floor: the detector calls most of them
#: houses.
#: These frames (seed 20261212), measured on an AMD EPYC Zen 3, in two city looks: this CPU's
#: and the one a CPU without FMA draws (GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA,-AVX,-AVX512F:
#: libm's last bits move 11 Portland footprint vertices by < 1e-9 m, and the look's trees and
#: ground are seeded by a hash of the footprints): mAP@0.5 0.505 / 0.517, private recall 0.907 /
#: 0.905, AP@0.5 sparse 0.835 / 0.837, dense 0.387 / 0.415, commercial 0.729 / 0.734 (the same
#: to 3 digits under NUMBA_CPU_NAME=generic ATEN_CPU_CAPABILITY=default ONEDNN_MAX_CPU_ISA=SSE41);
#: colours permuted: mAP@0.5 within 0.010 / 0.009. Each floor lies at least twice the two looks'
#: difference under the lower of them; dense was 0.38, 0.007 under this CPU's 0.387, now 0.33.
FLOOR_MAP50 = 0.45
FLOOR_PRIVATE_RECALL = 0.87
FLOOR_CLASS_AP50 = {"sparse": 0.75, "dense": 0.33, "commercial": 0.60}


def _eval(tmp, colours: str):
    import torch
    from perception.data import YoloDataset
    from perception.evaluate import evaluate_model
    from perception.weights import load_model, operating_conf
    from scmp_sim.datagen.dataset import generate_dataset
    from scmp_sim.datagen.settings import Appearance

    st = generate_dataset(tmp / colours, None, FRAMES, seed=SEED, split_name="val", progress=False,
                          cache_dir=tmp / "meshes", appearance=Appearance(colours=colours))
    assert st.total_boxes >= 8 * FRAMES, st.summary()
    prev = torch.get_num_threads()
    torch.set_num_threads(min(2, prev))
    try:
        model, wf = load_model(WEIGHTS)
        r = evaluate_model(model, wf.config, YoloDataset(tmp / colours, "val", wf.config.img_size),
                           conf=operating_conf(wf))
    finally:
        torch.set_num_threads(prev)
    print(f"\n[{colours}] {st.sources}: {st.images} frames, {st.total_boxes} boxes\n{r.summary()}")
    return st, r


@pytest.fixture(scope="module")
def permuted_eval(tmp_path_factory, fresh_eval):
    pytest.importorskip("pybullet")
    return _eval(fresh_eval[2], "permuted")


@pytest.fixture(scope="module")
def fresh_eval(tmp_path_factory):
    pytest.importorskip("torch")
    pytest.importorskip("pybullet")
    tmp = tmp_path_factory.mktemp("fresh")
    st, r = _eval(tmp, "drawn")
    return r, st, tmp


@pytest.mark.slow
def test_shipped_weights_on_fresh_held_out_frames(fresh_eval):
    r = fresh_eval[0]
    assert r.map50 >= FLOOR_MAP50, r.summary()
    assert r.private_recall >= FLOOR_PRIVATE_RECALL, r.summary()
    assert all(r.ap50[c] >= f for c, f in FLOOR_CLASS_AP50.items()), r.summary()


@pytest.mark.slow
def test_classes_are_not_told_by_colour(fresh_eval, permuted_eval):
    """The same frames with colours permuted among classes: the same boxes, other pixels, and
    mAP@0.5 within 0.02 (the issue's bound)."""
    import json

    import cv2
    import numpy as np
    r, st, tmp = fresh_eval
    st2, r2 = permuted_eval
    a = json.loads((tmp / "drawn" / "val.json").read_text())["images"]
    b = json.loads((tmp / "permuted" / "val.json").read_text())["images"]
    assert [x["boxes"] for x in a] == [x["boxes"] for x in b]            # same poses, same labels
    diff = []
    for x in a[:20]:
        ia = cv2.imread(str(tmp / "drawn" / x["image"]))
        ib = cv2.imread(str(tmp / "permuted" / x["image"]))
        diff.append(float(np.abs(ia.astype(int) - ib.astype(int)).mean()))
    assert np.median(diff) > 2.0, diff                                    # the buildings were re-coloured
    assert abs(r.map50 - r2.map50) <= 0.02, (r.summary(), r2.summary())
    assert abs(r.private_recall - r2.private_recall) <= 0.03, (r.summary(), r2.summary())
