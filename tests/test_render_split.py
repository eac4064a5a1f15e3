"""A camera frame rendered by two processes (scmp_sim/sim/render_split.py): the same frame as one
process renders, up to TinyRenderer's per-band depth interpolation, on a real scene."""

from __future__ import annotations

import time

import numpy as np
import pytest

from scmp_sim.sim.render_split import ReplicaSpec, SplitRender
from scmp_sim.sim.vehicle import sim_vehicle_for
from scmp_sim.world.defaults import load_world


def _wait_ready(split: SplitRender, timeout_s: float = 120.0) -> None:
    t0 = time.monotonic()
    while split.state == "starting" and time.monotonic() - t0 < timeout_s:
        if split._poll_ready():
            break
        time.sleep(0.2)


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """Two vehicles over the embedded city at the same pose, one splitting its frames."""
    sc = load_world(None)
    cache = tmp_path_factory.mktemp("cache")
    a = sim_vehicle_for(sc, cache_dir=cache, split_render=True, renderer="tiny")
    b = sim_vehicle_for(sc, cache_dir=cache, split_render=False, renderer="tiny")
    try:
        for v in (a, b):
            v.arm()
            assert v.takeoff(15.0)
        _wait_ready(a.renderer.split)
        yield sc, a, b
    finally:
        a.close()
        b.close()


def test_rows_of_the_whole_frame_are_the_frame(pair):
    sc, _, b = pair
    f = b.capture()
    r = b.renderer
    rgb, depth, seg = r.render_rows(b.scene, f.position, f.rotation, f.intrinsics, (0, f.intrinsics.height))
    assert np.array_equal(rgb, f.rgb) and np.array_equal(seg, f.segmentation)
    assert np.array_equal(depth, f.depth)
    with pytest.raises(ValueError, match="rows"):
        r.render_rows(b.scene, f.position, f.rotation, f.intrinsics, (10, 10))


def _same_frame(rgb, depth, seg, frame) -> None:
    """What the split must keep: RGB and segmentation to the bit (shadow edges aside: a shadow
    decision may flip where a point's depth differs in its last bits; at most 0.01 % of the
    pixels), the ground's depth to the bit, rasterised depths within a relative 2e-3."""
    assert np.array_equal(seg, frame.segmentation)
    diff = np.any(rgb != frame.rgb, axis=2)
    assert diff.sum() <= max(2, diff.size // 10000), int(diff.sum())
    assert np.array_equal(np.isfinite(depth), np.isfinite(frame.depth))
    ground = frame.segmentation == -2
    assert np.array_equal(depth[ground], frame.depth[ground])
    fin = np.isfinite(depth)
    rel = np.abs(depth[fin] - frame.depth[fin]) / frame.depth[fin]
    assert rel.max() <= 2e-3, float(rel.max())


@pytest.mark.parametrize("target", [(150.0, 120.0, 15.0), (150.0, 120.0, 45.0), (240.0, 200.0, 45.0)])
def test_split_frames_are_the_whole_frames(pair, target):
    """The helper's rows and this process's rows make the frame one process renders (see
    :func:`_same_frame`), at the split row the timing chose and at every even row."""
    sc, a, b = pair
    split = a.renderer.split
    assert split.state == "ready", split.detail
    for v in (a, b):
        assert v.goto(target, timeout_s=60.0)
    n0 = split.frames_split
    fa, fb = a.capture(), b.capture()
    assert split.frames_split == n0 + 1, "the frame was not split"
    assert np.allclose(fa.position, fb.position, atol=1e-9) and np.allclose(fa.rotation, fb.rotation, atol=1e-12)
    _same_frame(fa.rgb, fa.depth, fa.segmentation, fb)
    k = fa.intrinsics
    for s in range(2, k.height - 1, 38 * 2):
        top = b.renderer.render_rows(b.scene, fa.position, fa.rotation, k, (0, s + 1))
        bottom = b.renderer.render_rows(b.scene, fa.position, fa.rotation, k, (s, k.height))
        _same_frame(*(np.concatenate([t[:s], u]) for t, u in zip(top, bottom)), fb)


def test_the_split_follows_the_measured_times(pair):
    sc, a, _ = pair
    split = a.renderer.split
    for k in range(6):
        assert a.goto((240.0 + 8 * k, 200.0, 45.0), timeout_s=60.0)
        a.capture()
    here, there = split.last_times
    assert here > 0 and there > 0
    assert 0.1 <= split.share <= 0.9


def test_a_helper_that_cannot_start_leaves_whole_frames(tmp_path):
    """A replica that fails to build (here: no meshes) says why; frames are then rendered here."""
    sc = load_world(None)
    with sim_vehicle_for(sc, cache_dir=tmp_path, split_render=False, renderer="tiny") as v:
        bad = SplitRender(ReplicaSpec(sc.city, None, {}, "tiny", tuple(v.renderer.light_direction)))
        try:
            _wait_ready(bad)
            assert bad.state == "failed" and bad.detail
            v.renderer.split = bad
            f = v.capture()
            assert f.rgb is not None and bad.frames_whole == 1 and bad.frames_split == 0
        finally:
            bad.close()
            v.renderer.split = None
        assert bad.state == "closed" and not bad._proc.is_alive()
