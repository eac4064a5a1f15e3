"""``scmp-sim bench mavlink``: the MAVLink link over loopback UDP.

A SITL endpoint (``scmp_sim.mavlink.sitl``, the PyBullet M100 in real time, in a thread) and a
plain pymavlink ground station in this process:

- command round trip: COMMAND_LONG (MAV_CMD_REQUEST_MESSAGE for HOME_POSITION, which the vehicle
  answers with a COMMAND_ACK) sent and its ACK received, ``--commands`` times, one at a time;
  median, 95th percentile and max in milliseconds. Also the same command through
  ``MavlinkVehicle``'s acknowledged-command path (its receive thread, ACK wait and retries).
- telemetry rates: messages per second by type over ``--seconds`` of hovering, as a ground
  station receives them (the endpoint's default stream rates).
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections import Counter

from scmp_sim.bench.report import emit_section, log, section_head
from scmp_sim.errors import UserError
from scmp_sim.world.scenario import load_scenario


SECTION = "mavlink"
TITLE = "MAVLink link"
DESCRIPTION = __doc__.splitlines()[0]
#: The world the SITL endpoint flies (embedded, small: the link is timed, not the city).
WORLD = "random-10"


def _pct(xs, q: float) -> float:
    """The ``q`` quantile of ``xs`` (nearest rank)."""
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def run(args) -> int:
    """``scmp-sim bench mavlink``: options commands, seconds, out."""
    # pymavlink, the SITL (pybullet): heavy; `scmp-sim` imports this module to build its parser, so it loads when the bench runs
    from scmp_sim.mavlink.link import free_port
    from scmp_sim.mavlink.sitl import SitlConfig, SitlEndpoint
    from scmp_sim.mavlink.vehicle import MavlinkVehicle
    from pymavlink import mavutil  # noqa: E402  (after MAVLINK20=1: mavutil picks MAVLink 2)
    from pymavlink.dialects.v20 import common as mav2  # noqa: E402

    if args.commands < 1 or args.seconds <= 0:
        raise UserError("--commands must be >= 1 and --seconds > 0")
    sc = load_scenario(WORLD)
    port = free_port()
    with tempfile.TemporaryDirectory() as cache:
        ep = SitlEndpoint(sc, SitlConfig(connect=f"udpout:127.0.0.1:{port}", video_port=None), cache_dir=cache)
        ep.start()
        try:
            gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
            hb = gcs.wait_heartbeat(timeout=15)
            if hb is None:
                raise UserError("the SITL endpoint sent no heartbeat within 15 s")
            sysid, compid = gcs.target_system, gcs.target_component
            # telemetry rates
            log(f"telemetry for {args.seconds:g} s ...")
            counts: Counter = Counter()
            t_end = time.monotonic() + args.seconds
            last_hb = 0.0
            while time.monotonic() < t_end:
                now = time.monotonic()
                if now - last_hb > 0.5:
                    gcs.mav.heartbeat_send(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                    last_hb = now
                m = gcs.recv_match(blocking=True, timeout=0.1)
                if m is not None and m.get_type() != "BAD_DATA":
                    counts[m.get_type()] += 1
            # raw command round trips
            log(f"{args.commands} command round trips ...")
            rtts = []
            lost = 0
            for i in range(args.commands):
                t0 = time.perf_counter()
                gcs.mav.command_long_send(sysid, compid, mav2.MAV_CMD_REQUEST_MESSAGE, 0,
                                          mav2.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
                ack = None
                while time.perf_counter() - t0 < 1.0:
                    m = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
                    if m is not None and m.command == mav2.MAV_CMD_REQUEST_MESSAGE:
                        ack = m
                        break
                if ack is None:
                    lost += 1
                else:
                    rtts.append(1000 * (time.perf_counter() - t0))
                if i % 20 == 0:
                    gcs.mav.heartbeat_send(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            gcs.close()
            # through MavlinkVehicle (its own heartbeat, receive thread and acknowledged commands)
            log("MavlinkVehicle acknowledged commands ...")
            v = MavlinkVehicle(f"udpin:127.0.0.1:{port}", geo=sc.grid.frame, grid=sc.grid)
            vrtts = []
            try:
                for i in range(max(10, args.commands // 10)):
                    t0 = time.perf_counter()
                    v._command(mav2.MAV_CMD_REQUEST_MESSAGE, [mav2.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0],
                               "request HOME_POSITION")
                    vrtts.append(1000 * (time.perf_counter() - t0))
            finally:
                v.close()
        finally:
            ep.close()
    lines = section_head(SECTION, TITLE, "scmp-sim bench mavlink", "scmp_sim/bench/mavlink.py") + [
             f"- the SITL endpoint (PyBullet M100 on {WORLD}, real time, in a thread) and a pymavlink ground "
             "station in one process, over loopback UDP, MAVLink 2", "",
             "| command round trip | n | median | p95 | max | lost |", "|---|---|---|---|---|---|"]
    if rtts:
        lines.append(f"| COMMAND_LONG (REQUEST_MESSAGE) -> COMMAND_ACK, raw pymavlink | {len(rtts)} | "
                     f"{statistics.median(rtts):.2f} ms | {_pct(rtts, 0.95):.2f} ms | {max(rtts):.2f} ms | {lost} |")
    lines.append(f"| the same through MavlinkVehicle (its receive thread, ACK wait, retries armed) | {len(vrtts)} | "
                 f"{statistics.median(vrtts):.2f} ms | {_pct(vrtts, 0.95):.2f} ms | {max(vrtts):.2f} ms | 0 |")
    lines += ["", f"Telemetry received by the ground station over {args.seconds:g} s (messages per second):", "",
              "| message | rate |", "|---|---|"]
    for name, n in sorted(counts.items(), key=lambda kv: -kv[1]):
        lines.append(f"| {name} | {n / args.seconds:.1f} Hz |")
    lines += ["", "Both ends share this 2-core machine with the simulation the endpoint steps in real time; over a "
              "radio link the air time dominates these figures."]
    emit_section(args.out, SECTION, TITLE, lines)
    return 0
