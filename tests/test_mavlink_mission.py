"""The same mission with --link sim and --link mavlink (the SITL endpoint on loopback, across a
thread boundary, real time x2): both reach the goal, fly the same cells with the same camera
modes and the same plans, and their arrival positions agree within ARRIVAL_TOLERANCE_M. Oracle
perception keeps it fast (it reads only the frame's camera position, so the MJPEG frames and
their telemetry-matched poses are exercised)."""

from __future__ import annotations

import numpy as np
import pytest

from mavlink_helpers import endpoint, free_udp_port
from scmp_sim.mission.events import EventBus
from scmp_sim.assembly import open_vehicle
from scmp_sim.mission.loop import run_mission
from scmp_sim.sensing.oracle import OraclePerception
from scmp_sim.world.scenario import load_scenario

#: Where each planning step's arrival is logged: the straight-run logic takes the step when the
#: vehicle passes pass_lead_m (0.5 m) before a cell centre; over MAVLink the loop sees the
#: position through 20 Hz telemetry (5 m/s: 0.25 m between samples) and a loopback round trip.
ARRIVAL_TOLERANCE_M = 1.5


class Recorder:
    def __init__(self) -> None:
        self.events = []

    def __call__(self, ev) -> None:
        self.events.append(ev)

    def of(self, kind: str):
        return [e for e in self.events if getattr(e, "kind", "") == kind]


def fly(sc, vehicle):
    bus = EventBus()
    rec = Recorder()
    bus.subscribe(rec)
    try:
        res = run_mission(sc, vehicle, OraclePerception(sc), "scmp", bus, perception_name="oracle")
    finally:
        bus.close()
    return res, rec


@pytest.mark.slow
def test_same_mission_over_sim_and_mavlink(tmp_path_factory):
    cache = tmp_path_factory.mktemp("meshes")
    sc = load_scenario("random-10")
    v = open_vehicle("sim", sc, cache_dir=cache, control_hz=60)
    try:
        res_sim, rec_sim = fly(sc, v)
    finally:
        v.close()
    port = free_udp_port()
    ep = endpoint(sc, cache, port, video_port=0, video_fps=10.0, speed=2.0)
    v = open_vehicle("mavlink", sc, connect=f"udpin:127.0.0.1:{port}", video=ep.video_url, cache_dir=cache,
                     control_hz=60)
    try:
        res_mav, rec_mav = fly(sc, v)
    finally:
        v.close()
        ep.close()
    assert res_sim.status == "goal", res_sim.detail
    assert res_mav.status == "goal", res_mav.detail
    np.testing.assert_array_equal(res_mav.cells, res_sim.cells)
    np.testing.assert_array_equal(res_mav.modes, res_sim.modes)
    plans_sim = [(p.phase, p.cells.tolist(), p.modes.tolist()) for p in rec_sim.of("plan")]
    plans_mav = [(p.phase, p.cells.tolist(), p.modes.tolist()) for p in rec_mav.of("plan")]
    assert plans_mav == plans_sim
    assert [c.mode for c in rec_mav.of("camera_mode")] == [c.mode for c in rec_sim.of("camera_mode")]
    a = np.array([s.position for s in rec_sim.of("step")])
    b = np.array([s.position for s in rec_mav.of("step")])
    d = np.linalg.norm(a - b, axis=1)
    assert d.max() < ARRIVAL_TOLERANCE_M, f"arrival positions differ by up to {d.max():.2f} m"
    assert res_mav.summary["pr"] == pytest.approx(res_sim.summary["pr"])
    assert res_mav.summary["frames"] == res_sim.summary["frames"]
    print(f"sim vs mavlink: {len(d)} steps, arrival difference mean {d.mean():.2f} m, max {d.max():.2f} m; "
          f"completion {res_sim.summary['completion_time_s']:.1f} s vs {res_mav.summary['completion_time_s']:.1f} s; "
          f"SITL lag {ep.stats.lag_s:.1f} s")
