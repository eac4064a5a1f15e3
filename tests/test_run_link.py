"""`scmp-sim run --link mavlink` across a process boundary: `scmp-sim sitl` in one process,
the mission in another, over loopback UDP and the SITL's MJPEG camera stream."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time

import pytest


def _free_port(kind=socket.SOCK_DGRAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.slow
def test_run_over_mavlink_against_the_sitl_process(tmp_path):
    port, vport = _free_port(), _free_port(socket.SOCK_STREAM)
    sitl = subprocess.Popen([sys.executable, "-m", "scmp_sim", "sitl", "random-10", "--connect",
                             f"udpout:127.0.0.1:{port}", "--speed", "2", "--video-port", str(vport), "--quiet",
                             "--cache-dir", str(tmp_path / "cache")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # wait until the SITL is up: its first datagram (a heartbeat) on the ground station's port
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.bind(("127.0.0.1", port))
        probe.settimeout(1.0)
        t0, up = time.time(), False
        while not up and time.time() - t0 < 120 and sitl.poll() is None:
            try:
                up = bool(probe.recvfrom(4096)[0])
            except socket.timeout:
                pass
        probe.close()
        assert up and sitl.poll() is None, sitl.stdout.read() if sitl.poll() is not None else "no heartbeat"
        out = tmp_path / "run"
        r = subprocess.run([sys.executable, "-m", "scmp_sim", "run", "random-10", "--link", "mavlink",
                            "--connect", f"udpin:127.0.0.1:{port}", "--video", f"http://127.0.0.1:{vport}/video.mjpg",
                            "--perception", "oracle", "--no-video", "--no-html", "--no-progress", "--out", str(out)],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        s = json.loads((out / "summary.json").read_text())
        assert s["status"] == "goal" and not s["crashed"], s
        log = [json.loads(l) for l in (out / "flight_log.jsonl").read_text().splitlines()]
        assert sum(1 for e in log if e["kind"] == "frame") >= s["steps"]     # frames came over the stream
    finally:
        sitl.terminate()
        try:
            sitl.wait(10)
        except subprocess.TimeoutExpired:
            sitl.kill()


def test_run_link_bad_input_is_one_line(tmp_path):
    for args, want in ((["--link", "mavlink"], "--connect"),
                       (["--link", "mavlink", "--connect", "bogus:thing"], "connection"),
                       (["--connect", "udpin:127.0.0.1:14550"], "--link mavlink"),
                       (["--signing-key", str(tmp_path / "k")], "--link mavlink")):
        r = subprocess.run([sys.executable, "-m", "scmp_sim", "run", "random-10", "--perception", "oracle",
                            "--out", str(tmp_path / "o"), "--force", *args], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 2, (args, r.stderr)
        assert want in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 or "pybullet build time" in r.stderr, r.stderr


def test_bench_mavlink_writes_its_section(tmp_path):
    out = tmp_path / "B.md"
    r = subprocess.run([sys.executable, "-m", "scmp_sim", "bench", "mavlink", "--commands", "10", "--seconds", "1",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    text = out.read_text()
    assert "<!-- BEGIN mavlink -->" in text and "COMMAND_ACK" in text
    assert "| ATTITUDE |" in text and "| HEARTBEAT |" in text
