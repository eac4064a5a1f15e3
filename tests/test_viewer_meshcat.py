"""The live meshcat view (scmp_sim.outputs.viewer.meshcat_view.MeshcatView): a real meshcat server
bound to 127.0.0.1 only, fed a real world's event stream, loaded by a real browser."""

from __future__ import annotations

import socket
import urllib.request

import pytest

from scmp_sim.outputs.viewer import scene3d as s3
from scmp_sim.outputs.viewer.browser import colour_fraction, find_chromium, screenshot_live
from scmp_sim.outputs.viewer.meshcat_view import MeshcatView
from scmp_sim.mission.replay import grid_events
from scmp_sim.outputs.viewer.server import listening_sockets
from scmp_sim.world.scenario import load_scenario


def _non_loopback_ipv4() -> str | None:
    """An address of this machine other than 127.x (to try connecting to), or None."""
    try:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.connect(("10.255.255.255", 1))      # no packet is sent: only picks the outgoing interface
        ip = s.getsockname()[0]
        s.close()
        return None if ip.startswith("127.") else ip
    except OSError:
        return None


@pytest.fixture(scope="module")
def events():
    return list(grid_events(load_scenario("synthetic-50"), "SC-MP", pose_hz=1.0))


def test_view_binds_loopback_only_and_draws_a_run(events):
    with MeshcatView() as view:
        assert view.url.startswith("http://127.0.0.1:")
        socks = listening_sockets(view.server.info.pid)
        assert socks, "the server listens on nothing"
        assert all(addr == "127.0.0.1" for addr, _ in socks), socks
        port = view.server.info.port
        assert ("127.0.0.1", port) in socks
        other = _non_loopback_ipv4()
        if other is not None:     # nothing answers on the machine's other address
            with pytest.raises(OSError):
                socket.create_connection((other, port), timeout=1.0).close()
        page = urllib.request.urlopen(view.url, timeout=10).read().decode()
        assert "MeshCat.Viewer" in page
        for ev in events:
            view.on_event(ev)
        assert view.started and view.drawing.tracker.version > 1
        assert any(lab == "phase1" for _, _, lab in view.drawing.tracker.edges())
        pid = view.server.info.pid
    assert not view.server.alive()
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
    assert pid > 0


@pytest.mark.skipif(find_chromium() is None, reason="chromium is not installed (Debian: apt-get install chromium): "
                                                    "the live view's browser check is skipped")
def test_browser_loads_the_live_view(events):
    """A real browser opens the live URL and gets the scene over meshcat's websocket."""
    with MeshcatView() as view:
        for ev in events:
            view.on_event(ev)
        shot = screenshot_live(view.url, wait_s=6.0, size=(1024, 700))
    assert shot.image is not None, shot.stderr
    img = shot.image
    assert img.std() > 20 and colour_fraction(img, (255, 255, 255), 8) < 0.9, "blank screenshot"
    assert colour_fraction(img, s3.PATH_COLOURS["reference"], 40) > 2e-4
    assert colour_fraction(img, s3.PATH_COLOURS["phase1"], 40) > 2e-4


def test_other_interfaces_only_when_asked():
    with MeshcatView(host="0.0.0.0") as view:
        socks = listening_sockets(view.server.info.pid)
        web = [a for a, p in socks if p == view.server.info.port]
        zmq = [a for a, p in socks if p != view.server.info.port]
        assert web == ["0.0.0.0"]
        assert zmq and all(a == "127.0.0.1" for a in zmq)    # the command socket stays on loopback


def test_pace_slows_the_stream_to_watching_speed(events):
    """pace = 20 simulated s per wall s: the first 4 s of poses take at least 0.2 s to publish."""
    import time

    head = [e for e in events if e.kind != "pose" or e.t <= 4.0][:60]
    head = [e for e in head if e.kind in ("run_started", "pose")]
    with MeshcatView(pace=20.0) as view:
        t0 = time.monotonic()
        for ev in head:
            view.on_event(ev)
        took = time.monotonic() - t0
        view.hold(timeout_s=0.05)
    span = max(e.t for e in head if e.kind == "pose") - min(e.t for e in head if e.kind == "pose")
    assert took >= span / 20.0 - 0.02
    with pytest.raises(ValueError):
        MeshcatView(pace=0)
