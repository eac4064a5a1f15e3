"""`scmp-sim run --link mavlink`: across a process boundary (`scmp-sim sitl` in one process, the
mission in another, over loopback UDP and the SITL's MJPEG camera stream), and against an
in-process SITL endpoint without any camera stream (the oracle flies on telemetry alone; YOLO is
refused before anything reaches the vehicle)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from mavlink_helpers import endpoint, free_udp_port
from scmp_sim.mavlink.link import free_port
from scmp_sim.cli import main
from scmp_sim.world.scenario import load_scenario


@pytest.mark.slow
def test_run_over_mavlink_against_the_sitl_process(tmp_path):
    port, vport = free_port(), free_port(socket.SOCK_STREAM)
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


def _flight_log(out):
    return [json.loads(line) for line in (out / "flight_log.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_oracle_over_mavlink_without_video_flies_to_the_goal(tmp_path, capsys):
    # issue 14: `run random-10 --link mavlink --connect ... --perception oracle` (no --video) armed, took
    # off and ended `error` ("this vehicle has no video source"); the oracle needs only the pose
    cache = tmp_path / "cache"
    port = free_udp_port()
    ep = endpoint(load_scenario("random-10"), cache, port, speed=2.0)    # video_port None: no stream at all
    try:
        assert ep.video_url is None
        out = tmp_path / "run"
        rc = main(["run", "random-10", "--link", "mavlink", "--connect", f"udpin:127.0.0.1:{port}",
                   "--perception", "oracle", "--no-progress", "--out", str(out)])     # with the video and HTML view
        cap = capsys.readouterr()
        assert rc == 0, cap.err
        assert ep.stats.commands > 0 and ep.stats.gcs_heartbeats > 0     # it did fly that SITL
    finally:
        ep.close()
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "goal" and not s["crashed"], s
    assert s["camera_images"] is False and s["frames"] >= s["steps"] > 0
    # the outputs that read frames take frames without pixels: none detached, both written
    assert s["event_errors"] == [], s["event_errors"]
    assert (out / "flight.mp4").read_bytes()[4:8] == b"ftyp" and (out / "view.html").stat().st_size > 10_000
    log = _flight_log(out)
    started = log[0]
    cs, origin = started["cell_size_m"], np.array(started["grid_origin"])
    cell_at = {0: started["start_cell"], **{r["step"]: r["cell"] for r in log if r["kind"] == "step"}}
    frames = [r for r in log if r["kind"] == "frame"]
    assert len(frames) == s["frames"]
    for f in frames:                 # pose-only frames: no pixels, the camera where telemetry put the vehicle
        assert f["size"] is None and np.asarray(f["camera_rotation"]).shape == (3, 3)
        centre = origin + (np.asarray(cell_at[f["step"]]) + 0.5) * cs
        assert np.linalg.norm(np.asarray(f["camera_position"]) - centre) < cs / 2, f
    # it senses what the simulator's camera frames sense: the same regions, cells and risk
    sim_out = tmp_path / "sim"
    assert main(["run", "random-10", "--perception", "oracle", "--no-video", "--no-html", "--no-progress",
                 "--out", str(sim_out), "--cache-dir", str(cache)]) == 0
    s_sim = json.loads((sim_out / "summary.json").read_text())
    assert s_sim["camera_images"] is True and s_sim["regions_detected_in_flight"] > 0
    for k in ("regions_detected_in_flight", "steps", "frames"):
        assert s[k] == s_sim[k], k
    assert s["pr"] == pytest.approx(s_sim["pr"])


def test_yolo_over_mavlink_without_video_is_refused_before_arming(tmp_path, capsys):
    # the missing video is a one-line error given before anything reaches the vehicle (it used to arm,
    # take off, and end `error` at the first frame)
    from scmp_sim.assembly import RunSpec, assemble_run
    from scmp_sim.errors import UserError
    from scmp_sim.mavlink.vehicle import MavlinkVehicle
    from scmp_sim.mission.config import MissionError
    from scmp_sim.mission.loop import run_mission
    from scmp_sim.sensing.factory import make_perception

    sc = load_scenario("random-10")
    port = free_udp_port()
    ep = endpoint(sc, tmp_path / "cache", port)
    connect = f"udpin:127.0.0.1:{port}"
    try:
        rc = main(["run", "random-10", "--link", "mavlink", "--connect", connect, "--perception", "yolo",
                   "--no-progress", "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and "--video" in err[0] and "--perception oracle" in err[0], err
        assert not (tmp_path / "o").exists()
        # a perception object that needs images, handed to assemble_run: refused before connecting
        yolo = make_perception("yolo", sc)
        with pytest.raises(MissionError, match="needs camera images"):
            assemble_run(sc, RunSpec(perception="oracle", link="mavlink", connect=connect), perception=yolo)
        time.sleep(0.5)
        assert ep.stats.messages == 0 and not ep.truth().armed      # nothing ever reached the SITL
        # and the loop's own guard, on a connected vehicle without video: no command before the error
        with MavlinkVehicle.for_scenario(sc, connect) as v:
            assert not v.has_camera
            with pytest.raises(UserError):
                v.capture()
            commands = ep.stats.commands
            with pytest.raises(MissionError, match="needs camera images"):
                run_mission(sc, v, yolo, "scmp", perception_name="yolo")
            time.sleep(0.5)
            assert ep.stats.commands == commands
        t = ep.truth()
        assert not t.armed and not t.airborne and t.mode == "STABILIZE", t
    finally:
        ep.close()
