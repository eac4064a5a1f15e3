"""The detector's training data (scmp_sim.datagen.dataset): boxes from the segmentation mask
agree with an independent pinhole projection of the buildings' corners on a hand-made scene,
the label rule drops small / sparse / hidden buildings and never labels ignored ones, the YOLO
files, dataset.yaml and JSON sidecar parse back and agree, output is deterministic per seed,
domain randomisation changes pixels but not boxes, and a small run over synthetic and random
worlds covers several classes. The hand-made scene is rendered in both scene looks ('city', the
default, and 'plain', ``Appearance(look="plain")``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from shapely import affinity
from shapely.geometry import box

from scmp_sim.datagen.dataset import generate_dataset
from scmp_sim.datagen.labels import boxes_from_segmentation, label_segmentation
from scmp_sim.datagen.poses import camera_pose
from scmp_sim.datagen.render import render_sample
from scmp_sim.datagen.settings import CLASSES, Appearance, LabelRule
from scmp_sim.datagen.source_scene import SourceScene
from scmp_sim.datagen.sources import Source
from scmp_sim.datagen.yolo_files import read_dataset_yaml
from scmp_sim.sim.look.roofs import load_roof_table, render_geometry
from scmp_sim.vehicle.segmentation import CLUTTER, SKY
from scmp_sim.world.city import Building, BuildingClass, City
from scmp_sim.world.synthetic import PORTLAND_GATEWAY

SIZE = 256
#: Per look: the plain look's random clutter (trees, patches) off; the city look's trees and
#: garages come from its ground cover (no knob).
NO_CLUTTER = {"plain": Appearance(look="plain", trees_per_ha=0.0, patches_per_ha=0.0), "city": Appearance(look="city")}
#: The city look's roofs beyond the collision prism (scmp_sim/sim/look/roof_types.toml): the largest
#: eave overhang (0.6 m, pitched roofs only, corners mitred up to ``mitre_limit``) and the most a
#: flat roof's parapet or rooftop equipment (stair box, HVAC unit) rises above the deck, which is
#: at the building's height (3 m, the tallest stair box).
_ROOFS = load_roof_table()
EAVE_MAX_M = max(_ROOFS.of(c).overhang_m[1] for c in BuildingClass)
RISE_MAX_M = max(_ROOFS.stair_height_m[1], _ROOFS.hvac_height_m[1], *(_ROOFS.of(c).parapet_m[1] for c in BuildingClass))


def _b(fp, h, cls, sid, reason=""):
    return Building(footprint=fp, height=h, cls=cls, source_id=sid, height_rule="height", ignored_reason=reason)


#: Camera at (0, 0, 150) looking straight down, hfov 80 deg, 256 px: 1 m at 145 m ~ 1 px.
HAND = [
    _b(box(-60, -45, -46, -33), 5.0, BuildingClass.SPARSE, "house"),            # 0: labelled
    _b(box(-12, 20, 6, 34), 7.0, BuildingClass.MEDIUM, "duplex"),               # 1: labelled
    _b(box(15, -70, 50, -40), 15.0, BuildingClass.DENSE, "apartments"),         # 2: labelled
    _b(box(-75, 15, -45, 50), 8.0, BuildingClass.OBSTACLE, "shop"),             # 3: labelled, commercial
    _b(box(60, 60, 61.5, 61.5), 3.0, BuildingClass.SPARSE, "tiny"),             # 4: < 64 px: dropped
    _b(box(0, -12, 4, -8), 2.5, BuildingClass.IGNORED, "shed", "footprint < 30 m2"),   # 5: never labelled
    _b(affinity.translate(affinity.rotate(box(-25, -1.5, 25, 1.5), 45, origin=(0, 0)), -20, -60),
       4.0, BuildingClass.SPARSE, "strip"),                                     # 6: fill < 30 %: dropped
    _b(box(35, -8, 47, 8), 50.0, BuildingClass.OBSTACLE, "tower"),              # 7: labelled
    _b(box(48.5, -2, 52, 2), 3.0, BuildingClass.SPARSE, "hidden"),              # 8: behind the tower: no pixels
]
LABELLED = {0: 0, 1: 1, 2: 2, 3: 3, 7: 3}
#: The hand scene is at ~1 px/m: the 64 px rule of the test (the default, 400 px, would drop
#: the house); the default is checked on its own below.
HAND_RULE = LabelRule(min_pixels=64, min_fill=0.3)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("meshes")


@pytest.fixture(scope="module", params=["city", "plain"])
def hand_scene(cache, request):
    city = City("hand", PORTLAND_GATEWAY, tuple(HAND), source="test")
    with SourceScene(Source("city:hand", city), cache, NO_CLUTTER[request.param]) as ss:
        assert ss.scene.look == request.param
        yield ss


def down_pose(heading_deg=0.0):
    return camera_pose((0.0, 0.0, 150.0), -90.0, heading_deg, SIZE, 80.0)


def projected_bbox(b: Building, pose, spec=None) -> tuple[int, int, int, int]:
    """Pixel box (inclusive indices) of a prism projected with the pinhole: pixel (u, v) is
    covered when its centre (u + 0.5, v + 0.5) lies inside the projection; the silhouette's
    box is the box of its 8 (or more) projected corners, roof and base. With ``spec`` (the city
    look's roof of the building): the corners of its rendered body instead (pitched roofs with
    eaves beyond the footprint, parapets and equipment above the height)."""
    k = pose.intrinsics
    if spec is not None:
        pts = np.asarray(render_geometry(b, spec).vertices, dtype=float)
    else:
        xy = np.asarray(b.footprint.exterior.coords)[:-1]
        pts = np.vstack([np.c_[xy, np.full(len(xy), b.base)], np.c_[xy, np.full(len(xy), b.base + b.height)]])
    cam = (pts - pose.position) @ pose.rotation          # rows: R^T (p - c)
    assert np.all(cam[:, 2] > 0)
    u = k.fx * cam[:, 0] / cam[:, 2] + k.cx
    v = k.fy * cam[:, 1] / cam[:, 2] + k.cy
    return (math.ceil(u.min() - 0.5), math.ceil(v.min() - 0.5), math.floor(u.max() - 0.5), math.floor(v.max() - 0.5))


@pytest.mark.parametrize("heading", [0.0, 30.0])
def test_boxes_match_projected_corners(hand_scene, heading):
    pose = down_pose(heading)
    s = render_sample(hand_scene, pose, None, HAND_RULE)
    got = {b.building: b for b in s.boxes}
    assert set(got) == set(LABELLED), f"boxes for buildings {sorted(got)}"
    for i, cls in LABELLED.items():
        b = got[i]
        assert b.cls == cls and b.source_id == HAND[i].source_id
        look = hand_scene.scene.city_look
        want = projected_bbox(HAND[i], pose, look.specs[i] if look is not None else None)
        assert all(0 <= x < SIZE for x in want), "test building must lie fully in view"
        assert np.max(np.abs(np.subtract((b.x0, b.y0, b.x1, b.y1), want))) <= 2, (i, (b.x0, b.y0, b.x1, b.y1), want)
        assert b.fill > 0.3 and b.pixels >= 64
    seg = s.segmentation
    assert not np.any(seg == 8), "the hidden building must be hidden by the tower"
    assert np.any(seg == 4) and np.sum(seg == 4) < 64, "the tiny building is visible but too small"
    strip = np.sum(seg == 6)
    assert strip >= 64, "the strip has enough pixels: it is the fill rule that drops it"
    # the ignored shed is drawn (as clutter) but never labelled: the plain look's clutter bodies
    # are reported as nothing (SKY), the city look's garages, sheds and trees as CLUTTER
    k = pose.intrinsics
    c = (np.array([2.0, -10.0, 2.5]) - pose.position) @ pose.rotation
    u, v = int(k.fx * c[0] / c[2] + k.cx), int(k.fy * c[1] / c[2] + k.cy)
    assert seg[v, u] == (CLUTTER if hand_scene.scene.look == "city" else SKY)
    ground = s.rgb[seg == -2].astype(float).mean(axis=0)
    assert np.abs(s.rgb[v, u].astype(float) - ground).max() > 20


def test_label_rule_on_a_hand_made_mask():
    city = City("m", PORTLAND_GATEWAY, tuple(_b(box(0, 0, 1, 1), 3.0, c, f"b{i}") for i, c in enumerate(
        [BuildingClass.SPARSE, BuildingClass.MEDIUM, BuildingClass.DENSE, BuildingClass.OBSTACLE, BuildingClass.IGNORED])))
    seg = np.full((60, 60), -2, dtype=np.int32)
    seg[2:12, 2:12] = 0                     # 100 px, full: kept
    seg[20:27, 20:29] = 1                   # 63 px: too small
    for k in range(30):                     # a thick diagonal: 90 px in a 32 x 30 box
        seg[30 + k, 28 + k:31 + k] = 2
    seg[45:55, 2:40] = 3                    # 380 px: kept
    seg[2:12, 40:50] = 4                    # ignored: never
    boxes = boxes_from_segmentation(seg, city, LabelRule(min_pixels=64, min_fill=0.3))
    assert [(b.building, b.cls, b.x0, b.y0, b.x1, b.y1, b.pixels) for b in boxes] == [
        (0, 0, 2, 2, 11, 11, 100), (3, 3, 2, 45, 39, 54, 380)]
    loose = boxes_from_segmentation(seg, city, LabelRule(min_pixels=10, min_fill=0.0))
    assert [b.building for b in loose] == [0, 1, 2, 3]
    assert loose[0].yolo(60, 60) == pytest.approx((7 / 60, 7 / 60, 10 / 60, 10 / 60))
    # what the rule drops becomes an ignore region when it shows enough pixels; the ignored
    # (unclassed) building never does
    kept, ign = label_segmentation(seg, city, LabelRule(min_pixels=64, min_fill=0.3, ignore_min_pixels=16))
    assert [b.building for b in kept] == [0, 3]
    assert [(b.building, b.cls, b.x0, b.y0, b.x1, b.y1, b.pixels) for b in ign] == [
        (1, 1, 20, 20, 28, 26, 63), (2, 2, 28, 30, 59, 59, 90)]
    assert [b.building for b in label_segmentation(seg, city, LabelRule(64, 0.3, ignore_min_pixels=80))[1]] == [2]


def test_randomisation_changes_pixels_not_boxes(hand_scene):
    pose = down_pose(10.0)
    a = render_sample(hand_scene, pose, np.random.default_rng(1), HAND_RULE)
    b = render_sample(hand_scene, pose, np.random.default_rng(2), HAND_RULE)
    plain = render_sample(hand_scene, pose, None, HAND_RULE)
    assert a.boxes == b.boxes == plain.boxes
    assert np.array_equal(a.segmentation, b.segmentation)
    on = a.segmentation >= 0
    diff = np.abs(a.rgb.astype(float) - b.rgb.astype(float))
    assert diff[on].mean() > 10 and diff[~on].mean() > 5


def _read_labels(path: Path) -> list[tuple[int, float, float, float, float]]:
    rows = []
    for line in path.read_text().splitlines():
        c, *v = line.split()
        rows.append((int(c), *map(float, v)))
    return rows


def test_small_run_writes_a_yolo_dataset(tmp_path, cache):
    out = tmp_path / "ds"
    st = generate_dataset(out, ["synthetic:0", "random:0"], 12, seed=3, image_size=192, cache_dir=cache, progress=False,
                          rule=LabelRule(min_pixels=64))
    assert st.images == 12 and st.images_per_source == {"synthetic:0": 6, "random:0": 6}
    imgs = sorted((out / "images" / "train").glob("*.jpg"))
    labels = sorted((out / "labels" / "train").glob("*.txt"))
    assert [p.stem for p in imgs] == [p.stem for p in labels] == [f"{i:05d}" for i in range(12)]
    import cv2
    assert cv2.imread(str(imgs[0])).shape == (192, 192, 3)
    seen = set()
    total = 0
    meta = json.loads((out / "train.json").read_text())
    assert meta["classes"] == list(CLASSES) and len(meta["images"]) == 12
    for rec, lab in zip(meta["images"], labels):
        rows = _read_labels(lab)
        assert len(rows) == len(rec["boxes"])
        for row, bx in zip(rows, rec["boxes"]):
            assert row[0] == bx["cls"] == CLASSES.index(bx["class"]) and 0 <= row[0] < 4
            assert all(0.0 <= x <= 1.0 for x in row[1:]) and row[3] > 0 and row[4] > 0
            assert row[1:] == pytest.approx(bx["yolo"], abs=2e-6)
            seen.add(row[0])
            total += 1
        cam = rec["camera"]
        assert 20.0 <= cam["altitude_m"] and -90.0 <= cam["pitch_deg"] <= -30.0
        assert 70.0 <= cam["intrinsics"]["hfov_deg"] <= 92.0
        r = np.array(cam["rotation"])
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-6)
    assert total > 0 and total == sum(st.boxes.values()) and len(seen) >= 3
    # ignore regions: one file per image beside the labels, rows = the sidecar's "ignore" list,
    # each a classed building that failed the rule with at least ignore_min_pixels pixels
    n_ign = 0
    for rec in meta["images"]:
        rows = _read_labels(out / "ignore" / "train" / Path(rec["label"]).name)
        assert len(rows) == len(rec["ignore"])
        labelled = {b["building"] for b in rec["boxes"]}
        for row, g in zip(rows, rec["ignore"]):
            assert row[0] == g["cls"] and g["building"] not in labelled
            x0, y0, x1, y1 = g["bbox_px"]
            fill = g["pixels"] / ((x1 - x0 + 1) * (y1 - y0 + 1))
            assert 16 <= g["pixels"] and (g["pixels"] < 64 or fill < 0.3)
            assert row[1:] == pytest.approx(((x0 + x1 + 1) / 384, (y0 + y1 + 1) / 384, (x1 - x0 + 1) / 192,
                                             (y1 - y0 + 1) / 192), abs=2e-6)
            n_ign += 1
    assert n_ign > 0 and n_ign == st.ignore_regions == meta["stats"]["ignore_regions"]
    # the sidecar's pose and intrinsics reproduce the boxes: each lies inside its building's
    # projected silhouette box (a synthetic building: footprint corners, base and roof; the
    # default city look's roofs may overhang the footprint by an eave and rise above the
    # height by a parapet or rooftop equipment: the footprint grown by EAVE_MAX_M, mitred as
    # the roofs are, up to RISE_MAX_M above)
    from scmp_sim.datagen.sources import load_source
    city = load_source("synthetic:0").city
    checked = 0
    for rec in meta["images"]:
        if rec["source"] != "synthetic:0":
            continue
        cam = rec["camera"]
        k = cam["intrinsics"]
        R, c = np.array(cam["rotation"]), np.array(cam["position"])
        for bx in rec["boxes"]:
            bld = city.buildings[bx["building"]]
            assert bld.source_id == bx["source_id"]
            grown = bld.footprint.buffer(EAVE_MAX_M, join_style="mitre", mitre_limit=_ROOFS.mitre_limit)
            xy = np.vstack([np.asarray(g.exterior.coords) for g in getattr(grown, "geoms", [grown])])
            pts = np.vstack([np.c_[xy, np.full(len(xy), bld.base)],
                             np.c_[xy, np.full(len(xy), bld.base + bld.height + RISE_MAX_M)]])
            q = (pts - c) @ R
            if np.any(q[:, 2] <= 0.5):
                continue
            u, v = k["fx"] * q[:, 0] / q[:, 2] + k["cx"], k["fy"] * q[:, 1] / q[:, 2] + k["cy"]
            x0, y0, x1, y1 = bx["bbox_px"]
            assert u.min() - 2 <= x0 and x1 <= u.max() + 2 and v.min() - 2 <= y0 and y1 <= v.max() + 2
            checked += 1
    assert checked > 5

    # a second split merges into dataset.yaml
    sv = generate_dataset(out, ["synthetic:100"], 3, seed=3, image_size=192, split_name="val", cache_dir=cache,
                          progress=False)
    assert sv.images == 3 and (out / "val.json").is_file()
    y = read_dataset_yaml(out / "dataset.yaml")
    assert y["train"] == "images/train" and y["val"] == "images/val" and y["nc"] == 4
    assert y["names"] == list(CLASSES) and Path(y["path"]) == out.resolve()
    try:
        import yaml
    except ImportError:
        yaml = None
    if yaml is not None:
        assert yaml.safe_load((out / "dataset.yaml").read_text()) == y
    assert len(list((out / "images" / "train").glob("*.jpg"))) == 12


def test_deterministic_per_seed(tmp_path, cache):
    def run(d, seed, app=None):
        generate_dataset(tmp_path / d, ["synthetic:1", "random:1"], 4, seed=seed, image_size=128, cache_dir=cache,
                         progress=False, appearance_seed=app)
        root = tmp_path / d
        return ([p.read_bytes() for p in sorted((root / "images" / "train").glob("*.jpg"))],
                [p.read_text() for p in sorted((root / "labels" / "train").glob("*.txt"))])
    a, b, c, d = run("a", 5), run("b", 5), run("c", 6), run("d", 5, app=99)
    assert a == b
    assert a[1] != c[1] and a[0] != c[0]
    assert a[1] == d[1] and all(x != y for x, y in zip(a[0], d[0]))   # same poses, other colours


def test_rerun_replaces_a_split(tmp_path, cache):
    out = tmp_path / "r"
    generate_dataset(out, ["random:2"], 5, image_size=96, cache_dir=cache, progress=False)
    generate_dataset(out, ["random:2"], 2, image_size=96, cache_dir=cache, progress=False)
    assert len(list((out / "images" / "train").glob("*.jpg"))) == 2
    assert len(json.loads((out / "train.json").read_text())["images"]) == 2
    assert "val" not in read_dataset_yaml(out / "dataset.yaml")


def test_view_culling_never_misses_a_visible_building(cache):
    """Re-colouring skips bodies outside the view frustum: every building the mask shows must be
    in the culled set, so the image is the one a full re-colouring gives."""
    from scmp_sim.datagen.settings import PoseRanges
    from scmp_sim.datagen.sources import load_source
    with SourceScene(load_source("synthetic:0"), cache) as ss:
        culled = 0
        for i in range(12):
            pose = ss.sample_pose(np.random.default_rng([7, i]), 128, PoseRanges())
            s = render_sample(ss, pose, None)
            seen, _ = ss.in_view(pose)
            shown = set(np.unique(s.segmentation[s.segmentation >= 0]).tolist())
            assert shown <= set(ss.indices[seen].tolist())
            culled += int((~seen).sum())
        assert culled > 0


def test_default_label_rule_and_class_mixing():
    """The default label rule (400 visible px, 30 % fill), and the 'mixed:' training cities:
    the synthetic city with shares of its houses re-classed, deterministically."""
    from scmp_sim.datagen.sources import DEFAULT_TRAIN_SOURCES, MIXED_SHARES, load_source, mix_classes
    assert LabelRule() == LabelRule(min_pixels=400, min_fill=0.3)
    city = City("m", PORTLAND_GATEWAY, (_b(box(0, 0, 1, 1), 3.0, BuildingClass.SPARSE, "b0"),))
    seg = np.full((40, 40), -2, dtype=np.int32)
    seg[0:20, 0:20] = 0
    assert [b.pixels for b in boxes_from_segmentation(seg, city)] == [400]
    seg[0, 0] = -2
    assert boxes_from_segmentation(seg, city) == []
    assert all(s.startswith("mixed:") for s in DEFAULT_TRAIN_SOURCES) and len(DEFAULT_TRAIN_SOURCES) == 40
    plain, mixed = load_source("synthetic:3").city, load_source("mixed:3").city
    assert len(plain.buildings) == len(mixed.buildings)
    changed = {}
    for a, b in zip(plain.buildings, mixed.buildings):
        assert a.footprint.equals(b.footprint) and a.height == b.height
        if a.cls is not b.cls:
            assert a.cls is BuildingClass.SPARSE
            changed[b.cls] = changed.get(b.cls, 0) + 1
    n_sparse = sum(b.cls is BuildingClass.SPARSE for b in plain.buildings)
    for cls, share in MIXED_SHARES.items():
        assert abs(changed.get(cls, 0) / n_sparse - share) < 0.08, (cls, changed, n_sparse)
    again = mix_classes(plain, 3)
    assert [b.cls for b in again.buildings] == [b.cls for b in mixed.buildings]


def test_class_palettes_are_disjoint_hue_families():
    """The class must be inferable from the roof: each class's palettes form their own family
    (warm / blue / teal / achromatic), no palette shared between classes."""
    import colorsys

    from scmp_sim.datagen.palettes import CLASS_PALETTES, PALETTES
    used = [set(CLASS_PALETTES[k]) for k in range(4)]
    for i in range(4):
        for j in range(i + 1, 4):
            assert not used[i] & used[j]
    hs = {k: [colorsys.rgb_to_hsv(*PALETTES[n][0]) for n in used[k]] for k in range(4)}
    assert all(s < 0.08 for _, s, _ in hs[3])                          # commercial: greys
    assert all(s > 0.3 for k in range(3) for _, s, _ in hs[k])         # residential: chromatic
    assert all(h < 0.1 for h, _, _ in hs[0])                           # houses: warm
    assert all(0.58 < h < 0.7 for h, _, _ in hs[1])                    # medium: blue
    assert all(0.45 < h < 0.56 for h, _, _ in hs[2])                   # dense: teal
