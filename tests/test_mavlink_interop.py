"""Interoperability and robustness of the SITL endpoint: MAVSDK (a MAVLink client nobody here
wrote: the native MAVSDK binding, pip package ``mavsdk``) connects, arms, takes off and reads
position; a fuzz of >= 100,000 random and mutated datagrams does not stop the flight."""

from __future__ import annotations

import random
import socket
import time

import numpy as np
import pytest

from mavlink_helpers import cache, endpoint, free_udp_port, world  # noqa: F401  (cache, world: fixtures)
from scmp_sim.mavlink.vehicle import MavlinkVehicle


def test_mavsdk_connects_arms_takes_off_and_reads_position(world, cache):
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import Telemetry

    port = free_udp_port()
    ep = endpoint(world, cache, port)
    try:
        cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
        m = mavsdk.Mavsdk(cfg)
        m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = m.first_autopilot(15.0)
        assert system is not None, "MAVSDK found no autopilot"
        action, telemetry = Action(system), Telemetry(system)
        action.set_takeoff_altitude(8.0)
        action.arm()
        assert ep.truth().armed or _wait(lambda: ep.truth().armed, 3.0)
        action.takeoff()
        assert _wait(lambda: telemetry.position().relative_altitude_m > 6.0, 30.0), telemetry.position().relative_altitude_m
        pos = telemetry.position()
        lon, lat = world.grid.frame.to_lonlat(*ep.truth().position[:2])
        assert abs(pos.latitude_deg - float(lat)) < 1e-5 and abs(pos.longitude_deg - float(lon)) < 1e-5
        assert abs(pos.relative_altitude_m - ep.truth().position[2]) < 1.0
        assert ep.truth().mode == "GUIDED" and ep.truth().airborne
    finally:
        ep.close()


def _wait(pred, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.1)
    return bool(pred())


def _fuzz_datagrams(n: int, seed: int = 7):
    """n datagrams: random bytes, truncated valid frames, bit-flipped valid frames (broken CRC),
    and valid frames addressed to another system; none of them commands system 1."""
    from pymavlink.dialects.v20 import ardupilotmega as mav2

    rng = random.Random(seed)
    enc = mav2.MAVLink(None, srcSystem=77, srcComponent=1)
    templates = [
        enc.heartbeat_encode(6, 8, 0, 0, 0),
        enc.command_long_encode(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0),          # disarm!, mutated only
        enc.command_long_encode(1, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0),               # land, mutated only
        enc.set_position_target_local_ned_encode(0, 1, 1, 1, 0b0000101111111000, 100.0, 100.0, -10.0,
                                                 0, 0, 0, 0, 0, 0, 0, 0),
        enc.command_long_encode(9, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0),          # for system 9
        enc.param_set_encode(9, 1, b"FS_GCS_ENABLE", 0.0, 9),
    ]
    frames = [bytes(t.pack(enc)) for t in templates]
    out = []
    for k in range(n):
        r = k % 5
        if r == 0:
            out.append(rng.randbytes(rng.randint(1, 64)))
        elif r == 1:                                                   # a frame cut short
            f = frames[rng.randrange(len(frames))]
            out.append(f[:rng.randint(1, len(f) - 1)])
        elif r == 2:                                                   # one byte flipped after the magic
            f = bytearray(frames[rng.randrange(3)])
            i = rng.randrange(1, len(f))
            f[i] ^= 1 << rng.randrange(8)
            out.append(bytes(f))
        elif r == 3:                                                   # valid, but for system 9, or a heartbeat
            out.append(frames[rng.choice((0, 4, 5))])
        else:                                                          # a magic byte and noise
            out.append(bytes([0xFD]) + rng.randbytes(rng.randint(9, 40)))
    return out


@pytest.mark.slow
def test_fuzz_does_not_stop_the_flight(world, cache):
    port = free_udp_port()
    ep = endpoint(world, cache, port, failsafe_action="none")
    v = MavlinkVehicle.for_scenario(world, f"udpin:127.0.0.1:{port}", link_timeout_s=5.0)
    fuzz = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        v.arm()
        assert v.takeoff(10.0)
        hover = np.array([25.0, 5.0, 10.0])
        assert v.goto(hover, timeout_s=30.0)
        n = 100_000
        grams = _fuzz_datagrams(n)
        d0 = ep.stats.datagrams
        t0 = time.monotonic()
        sent = 0
        last = 0.0
        # paced to what the endpoint reads (a loopback socket buffer holds ~200 small datagrams; what
        # the kernel drops is not read, so keep sending until the endpoint has read n)
        while ep.stats.datagrams - d0 < n:
            now = time.monotonic()
            if sent - (ep.stats.datagrams - d0) < 100 or now - last > 0.02:
                for k in range(50):
                    fuzz.sendto(grams[(sent + k) % n], ep.address)
                sent += 50
                last = now
            else:
                time.sleep(0.001)
            assert ep._thread.is_alive(), "the endpoint loop died"
            assert now - t0 < 900, f"the endpoint stopped reading ({ep.stats.datagrams - d0} of {n})"
        wall = time.monotonic() - t0
        tr = ep.truth()
        assert ep._thread.is_alive() and not tr.crashed and tr.armed and tr.airborne
        assert np.linalg.norm(tr.position - hover) < 1.0
        s = ep.stats
        assert s.dropped >= 0.55 * n, s.summary()            # random, cut and flipped frames
        assert s.not_for_us > 0 and s.handler_errors == 0
        # the link still works: a command after the storm
        assert v.goto((25.0, 15.0, 10.0), timeout_s=30.0)
        assert not v.lost
        print(f"fuzz: {n} datagrams in {wall:.1f} s; {s.summary()}; sim lag {s.lag_s:.2f} s")
    finally:
        fuzz.close()
        v.close()
        ep.close()
