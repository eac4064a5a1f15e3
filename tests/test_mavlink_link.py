"""The MAVLink link over loopback UDP, no mocks: MavlinkVehicle against the SITL endpoint (arm, take
off, goto, gimbal and camera, land, telemetry against the simulation), link loss and the failsafe,
signing, bad input. Each test flies its own endpoint (a thread) on a small boxes world."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mavlink_helpers import Relay, cache, endpoint, free_udp_port, world  # noqa: F401  (cache, world: fixtures)
from scmp_sim.assembly import open_vehicle
from scmp_sim.mavlink.link import LinkError, parse_connection
from scmp_sim.mavlink.signing import SigningError, load_key, setup_signing, write_key
from scmp_sim.mavlink.vehicle import MavlinkVehicle
from scmp_sim.vehicle import Vehicle, VehicleError


def test_mavlink_vehicle_flies_the_sitl(world, cache):
    port = free_udp_port()
    ep = endpoint(world, cache, port, video_port=0, video_fps=10.0)
    v = open_vehicle("mavlink", world, connect=f"udpin:127.0.0.1:{port}", video=ep.video_url, control_hz=60)
    try:
        assert isinstance(v, Vehicle)
        assert v.autopilot == "ardupilot" and v.target_system == 1
        tr = ep.truth()
        assert np.linalg.norm(v.state().position - tr.position) < 0.02      # geo origin, 1e-7 deg quantised
        v.set_camera_mode("nominal")
        v.arm()
        assert v.state().armed and v.mode == "GUIDED"
        assert v.takeoff(15.0, timeout_s=30.0)
        assert v.goto((35.0, 5.0, 15.0), speed_m_s=5.0, timeout_s=30.0)
        st, tr = v.state(), ep.truth()
        assert abs(st.t - tr.t) < 0.2                                        # the vehicle clock is the sim's
        assert np.linalg.norm(st.position - tr.position) < 0.3               # 20 Hz telemetry, hovering
        assert st.airborne and not st.crashed
        v.set_camera_mode("privacy")
        assert v.set_gimbal(30.0, 0.0, wait=True)
        assert abs(ep.truth().gimbal_pitch_deg - 30.0) < 1.0
        assert abs(math.degrees(v.state().gimbal_pitch) - 30.0) < 1.0
        assert not v.set_gimbal(-120.0, 0.0, wait=False)                      # below the Z3's limit: saturates
        v.set_gimbal(-90.0, 0.0, wait=True)
        # a frame while flying: its camera pose is the simulator's at (about) the frame's time
        v.goto((35.0, 30.0, 15.0), speed_m_s=5.0, timeout_s=1.0)
        f = v.capture()
        assert f.rgb.shape == (120, 160, 3) and f.segmentation is None
        d = min(np.linalg.norm(f.position - p) for _, p in ep.camera_log)
        assert d < 0.5, f"frame pose {d:.2f} m from every rendered camera position"
        assert v.goto((35.0, 30.0, 15.0), timeout_s=30.0)
        # the geofence refuses a target outside the world, with one line that says so
        with pytest.raises(VehicleError, match="Fence") as e:
            v.goto((500.0, 30.0, 15.0))
        assert "\n" not in str(e.value)
        assert ep.stats.fence_rejected == 1
        assert v.land()
        st = v.state()
        assert not st.armed and not st.airborne
        kinds = [e.kind for e in v.events()]
        assert "takeoff" in kinds and "landed" in kinds
    finally:
        v.close()
        ep.close()


def test_link_drop_mid_flight_failsafe_and_link_lost(world, cache):
    client_port = free_udp_port()
    relay = Relay(client_port)
    ep = endpoint(world, cache, relay.port, failsafe_timeout_s=2.0, failsafe_action="rtl", rtl_alt_m=25.0)
    v = MavlinkVehicle.for_scenario(world, f"udpin:127.0.0.1:{client_port}", link_timeout_s=1.5)
    try:
        v.arm()
        assert v.takeoff(10.0)
        assert v.goto((25.0, 5.0, 10.0), timeout_s=30.0)
        relay.cut()
        t_cut = time.monotonic()
        while not ep.failsafes and time.monotonic() - t_cut < 10.0:
            time.sleep(0.05)
        assert ep.failsafes, "the vehicle never entered its failsafe"
        wall, _, action, silence = ep.failsafes[0]
        assert action == "RTL"
        t_fs = time.monotonic()      # truth() is the snapshot of the loop's last tick: one tick behind
        while ep.truth().mode != "RTL" and time.monotonic() - t_fs < 1.0:
            time.sleep(0.02)
        assert ep.truth().mode == "RTL"
        assert 2.0 <= silence < 2.0 + 2.0                     # within 2 s of the configured timeout
        assert wall - t_cut < 4.0
        assert any("GCS Failsafe" in t for _, t in ep.status_texts())
        # the mission side: link lost is an event, and the next command raises, one line
        while not v.lost and time.monotonic() - t_cut < 5.0:
            time.sleep(0.05)
        assert any(e.kind == "link" and "link lost" in e.detail for e in v.events())
        with pytest.raises(VehicleError, match="link lost"):
            v.goto((35.0, 5.0, 10.0))
        # the vehicle climbs to the RTL altitude on its own
        t0 = time.monotonic()
        while ep.truth().position[2] < 20.0 and time.monotonic() - t0 < 15.0:
            time.sleep(0.1)
        assert ep.truth().position[2] >= 20.0
    finally:
        v.close()
        ep.close()
        relay.close()


def test_signing_rejects_unsigned_and_accepts_signed(world, cache, tmp_path):
    key = write_key(tmp_path / "key.hex")
    assert load_key(tmp_path / "key.hex") == key
    port = free_udp_port()
    ep = endpoint(world, cache, port, signing_key=key)
    try:
        from pymavlink import mavutil

        # an unsigned client hears the (signed) telemetry, but its COMMAND_LONG is dropped: no ACK
        raw = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254, dialect="ardupilotmega")
        assert raw.wait_heartbeat(timeout=10) is not None
        before = ep.stats.signature_rejected
        raw.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = raw.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.5)
        assert ack is None
        assert ep.stats.signature_rejected > before and not ep.truth().armed
        raw.close()
        # the wrong key: refused the same way
        wrong = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=253, dialect="ardupilotmega")
        assert wrong.wait_heartbeat(timeout=10) is not None
        setup_signing(wrong.mav, bytes(range(32)))
        n = ep.stats.signature_rejected
        wrong.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        time.sleep(0.5)
        assert ep.stats.signature_rejected > n and not ep.truth().armed
        wrong.close()
        # the right key: commands work
        v = MavlinkVehicle(f"udpin:127.0.0.1:{port}", geo=world.grid.frame, signing_key=tmp_path / "key.hex")
        try:
            v.arm()
            assert v.state().armed and ep.truth().armed
        finally:
            v.close()
    finally:
        ep.close()


def test_refused_and_unanswered_commands_raise_one_line(world, cache):
    port = free_udp_port()
    ep = endpoint(world, cache, port)
    v = MavlinkVehicle.for_scenario(world, f"udpin:127.0.0.1:{port}", ack_timeout_s=0.3, retries=2)
    try:
        with pytest.raises(VehicleError, match="refused") as e:        # take-off before arming: DENIED
            v._set_mode("GUIDED")
            v.takeoff(10.0)
        assert "not armed" in str(e.value) and "\n" not in str(e.value)
        with pytest.raises(VehicleError, match="fly|refused|acknowledge"):   # not flying: target ignored
            v.goto((20.0, 5.0, 10.0))
        ep.stop()                                                      # the vehicle goes silent
        with pytest.raises(VehicleError, match="no COMMAND_ACK|link lost"):
            v.arm()
    finally:
        v.close()
        ep.close()


def test_bad_input_is_one_line(tmp_path, world):
    for bad in ("", "udpin", "udpin:127.0.0.1:99999", "tcp:localhost", "/dev/ttyUSB0", "bogus:1:2", "udpout:h:0"):
        with pytest.raises(LinkError) as e:
            parse_connection(bad)
        assert "\n" not in str(e.value)
    for content in (b"", b"short", b"z" * 64, bytes(33)):
        (tmp_path / "k").write_bytes(content)
        with pytest.raises(SigningError) as e:
            load_key(tmp_path / "k")
        assert "\n" not in str(e.value)
    with pytest.raises(SigningError, match="cannot read"):
        load_key(tmp_path / "missing")
    port = free_udp_port()                                             # nobody there: no heartbeat
    t0 = time.monotonic()
    with pytest.raises(LinkError, match="no heartbeat") as e:
        MavlinkVehicle(f"udpin:127.0.0.1:{port}", connect_timeout_s=1.0)
    assert time.monotonic() - t0 < 5 and "\n" not in str(e.value)
    with pytest.raises(LinkError, match="refused"):
        MavlinkVehicle(f"tcp:127.0.0.1:{free_udp_port()}", connect_timeout_s=1.0)
    with pytest.raises(VehicleError, match="needs --connect"):
        open_vehicle("mavlink", world)
    with pytest.raises(VehicleError, match="unknown link"):
        open_vehicle("carrier-pigeon", world)
    with pytest.raises(VehicleError, match="for --link mavlink"):
        open_vehicle("sim", world, connect="udpin:127.0.0.1:14550")


def test_sitl_cli_bad_input_is_one_line(tmp_path):
    from scmp_sim.cli import main

    (tmp_path / "garbage.key").write_text("not a key")
    for argv in (["sitl", "random-10", "--speed", "0"], ["sitl", "random-10", "--signing-key", str(tmp_path / "garbage.key")],
                 ["sitl", "random-10", "--connect", "tcp:127.0.0.1:5760"], ["sitl", "no-such-world"],
                 ["sitl", "random-10", "--resolution", "big"]):
        assert main(argv) == 2
