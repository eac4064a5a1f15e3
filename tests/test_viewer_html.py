"""The static HTML view (scmp_sim.outputs.viewer.html.HtmlRecorder) of a run: self-contained, animated,
renders in headless Chromium with the paper's Fig. 2 path colours and fetches nothing.

The run is a grid-level SC-MP flight of the real synthetic-50 world with the real planner
(scmp_sim.mission.replay), plus one camera-reconfigured segment so all three path colours show;
no simulator, no mission loop."""

from __future__ import annotations

import base64
import re

import numpy as np
import pytest
import umsgpack

from scmp_sim.outputs.viewer import scene3d as s3
from scmp_sim.outputs.viewer.browser import colour_fraction, find_chromium, page_requests, screenshot
from scmp_sim.outputs.viewer.html import HtmlRecorder
from scmp_sim.mission.replay import grid_events, with_camera_segment
from scmp_sim.world.scenario import load_scenario


@pytest.fixture(scope="module")
def run_events():
    sc = load_scenario("synthetic-50")
    return with_camera_segment(list(grid_events(sc, "SC-MP", pose_hz=2.0)), after_step=40)


@pytest.fixture(scope="module")
def html_file(run_events, tmp_path_factory):
    path = tmp_path_factory.mktemp("html") / "run.html"
    rec = HtmlRecorder(path)
    for ev in run_events:
        rec.on_event(ev)
    rec.close()
    return path


def _commands(page: str) -> list[dict]:
    return [umsgpack.unpackb(base64.b64decode(b))
            for b in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", page)]


def test_html_is_self_contained_and_animated(run_events, html_file):
    page = html_file.read_text()
    assert "<!DOCTYPE html>" in page[:200]
    # nothing loads from elsewhere: no external script / link / img / css url, only data: URLs
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page, re.I)
    assert not re.search(r"""url\(\s*["']?(https?:)?//""", page, re.I)
    assert not re.search(r"""fetch\(\s*["'](https?:)?//""", page, re.I)
    assert "var viewer = new MeshCat.Viewer" in page
    cmds = _commands(page)
    kinds = {c["type"] for c in cmds}
    assert {"set_object", "set_transform", "set_animation"} <= kinds
    anim = next(c for c in cmds if c["type"] == "set_animation")
    by_path = {a["path"]: a["clip"] for a in anim["animations"]}
    uav = by_path["/meshcat/world/uav"]
    assert {t["name"] for t in uav["tracks"]} == {".position", ".quaternion"}
    poses = [e for e in run_events if e.kind == "pose"]
    pos_keys = next(t for t in uav["tracks"] if t["name"] == ".position")["keys"]
    assert len(pos_keys) == len(poses)             # 2 Hz poses under 5 Hz keyframes: every pose kept
    assert np.allclose(np.array(pos_keys[-1]["value"]), poses[-1].position, atol=1e-6)
    # plan versions appear and disappear over time; the last one stays
    versions = sorted(p for p in by_path if "/paths/trajectory/" in p)
    assert len(versions) >= 3
    objs = {c["path"] for c in cmds if c["type"] == "set_object"}
    assert "/meshcat/world/paths/reference" in objs and "/meshcat/world/buildings" in objs
    assert any(p.endswith("/phase1") for p in objs) and any(p.endswith("/phase2") for p in objs)
    assert any(p.startswith("/meshcat/world/regions/known/") for p in objs)


chromium = find_chromium()
needs_chromium = pytest.mark.skipif(chromium is None, reason="chromium is not installed (Debian: apt-get install "
                                                             "chromium): the browser rendering tests are skipped")


@needs_chromium
def test_html_renders_offline_with_fig2_colours(html_file):
    shot = screenshot(f"file://{html_file}#t=end", size=(1280, 800), virtual_time_ms=8000)
    assert shot.image is not None, shot.stderr
    img = shot.image
    assert img.std() > 20 and colour_fraction(img, (255, 255, 255), 8) < 0.9, "blank screenshot"
    for label in ("reference", "phase1", "phase2"):
        frac = colour_fraction(img, s3.PATH_COLOURS[label], 40)
        assert frac > 2e-4, f"no {label} pixels ({frac:.2e})"
    assert page_requests(shot) == [], f"the static HTML fetched from the network: {page_requests(shot)}"


@needs_chromium
def test_network_check_sees_a_fetch(tmp_path):
    """Control for the test above: a page that loads an image from the internet is caught."""
    page = tmp_path / "fetches.html"
    page.write_text('<html><body style="background:#fff"><img src="http://scmp-test.invalid/x.png">'
                    '<p>hello</p></body></html>')
    shot = screenshot(f"file://{page}", size=(320, 200), virtual_time_ms=2000)
    assert any("scmp-test.invalid" in r for r in page_requests(shot)), shot.requests


def test_recorder_without_a_run_writes_a_note(tmp_path):
    rec = HtmlRecorder(tmp_path / "empty.html")
    rec.close()
    assert "no RunStarted" in (tmp_path / "empty.html").read_text()
