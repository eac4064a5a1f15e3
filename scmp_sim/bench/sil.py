"""``scmp-sim bench sil``: real-time factor of a full software-in-the-loop mission.

One SC-MP mission (scmp_sim/mission/loop.py) over portland-gateway-100 (synthetic-100 when the
Portland data directory is not given) with YOLO perception in the loop: physics and flight
control, one camera frame per planning step, detector + localisation + fusion, planner steps,
the flight log to a temporary file. Real-time factor = simulated flight seconds / wall seconds
of the whole mission (take-off included, vehicle and scene construction not). The wall time is
split by timing the ``capture`` and ``observe`` calls (thin wrappers around the vehicle and the
perception) and the planner's own step times; the rest is flying (physics, controller,
telemetry listeners, event publishing).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from scmp_sim.cli import UserError

SECTION = "sil"
GOAL_RTF = 10.0


class _TimedVehicle:
    """The vehicle with its ``capture`` calls timed (everything else passes through)."""

    def __init__(self, inner) -> None:
        self._inner = inner
        self.capture_s = 0.0
        self.captures = 0

    def capture(self):
        t0 = time.perf_counter()
        try:
            return self._inner.capture()
        finally:
            self.capture_s += time.perf_counter() - t0
            self.captures += 1

    def __getattr__(self, name):
        return getattr(self._inner, name)


class _TimedPerception:
    def __init__(self, inner) -> None:
        self._inner = inner
        self.observe_s = 0.0

    def observe(self, frame):
        t0 = time.perf_counter()
        try:
            return self._inner.observe(frame)
        finally:
            self.observe_s += time.perf_counter() - t0

    def __getattr__(self, name):
        return getattr(self._inner, name)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def bench_sil(sc, perception_kind: str, planner: str, control_hz: int, cache_dir) -> dict:
    from scmp_sim.mission.events import EventBus
    from scmp_sim.outputs.flightlog import FlightLog
    from scmp_sim.mission.loop import run_mission
    from scmp_sim.cli.run import make_perception, make_vehicle

    per = _TimedPerception(make_perception(perception_kind, sc))
    t0 = time.perf_counter()
    raw = make_vehicle(sc, cache_dir, control_hz)
    setup = time.perf_counter() - t0
    v = _TimedVehicle(raw)
    with tempfile.TemporaryDirectory() as d:
        bus = EventBus()
        bus.subscribe(FlightLog(Path(d) / "flight_log.jsonl"))
        try:
            res = run_mission(sc, v, per, planner, bus, perception_name=perception_kind)
        finally:
            bus.close()
            raw.close()
    s = res.summary
    plan_s = s["plan_time_mean_s"] * max(1, s["frames"])
    wall = s["wall_time_s"]
    return {"summary": s, "setup_s": setup, "capture_s": v.capture_s, "captures": v.captures,
            "observe_s": per.observe_s, "plan_s": plan_s,
            "fly_s": wall - v.capture_s - per.observe_s - plan_s, "renderer": getattr(raw.renderer, "name", "?")}


def run_sil_bench(args) -> int:
    from scmp_sim.bench.planner import bench_world, emit_section, section_head

    sc, note = bench_world(args.world, args.data_dir)
    from scmp_sim.mission.loop import MissionError, planner_name

    try:
        planner_name(args.planner)
    except MissionError as e:
        raise UserError(str(e)) from None
    if args.control_hz < 1 or 240 % args.control_hz:
        raise UserError(f"--control-hz must divide the 240 Hz physics rate, got {args.control_hz}")
    _log(f"bench sil on {sc.name}{note}: one {args.planner} mission with {args.perception} perception ...")
    r = bench_sil(sc, args.perception, args.planner, args.control_hz, args.cache_dir)
    s = r["summary"]
    wall = s["wall_time_s"]
    rtf = s["realtime_factor"] or 0.0
    def row(label: str, sec: float, what: str) -> str:
        return f"| {label} | {sec:.1f} s | {100 * sec / wall:.0f}% | {what} |"

    n = max(1, r["captures"])
    lines = section_head(SECTION, "Software in the loop", "scmp-sim bench sil", "scmp_sim/bench/sil.py") + [
             f"- mission: `{sc.name}`{note}, {s['planner']}, {args.perception} perception (shipped detector, 1 torch "
             f"thread), controller at {args.control_hz} Hz, renderer {r['renderer']} at 416x416, one frame per "
             f"planning step, flight log written; status **{s['status']}**, {s['steps']} steps, "
             f"{s['sim_time_s']:.0f} s simulated in {wall:.1f} s wall (vehicle and scene set-up {r['setup_s']:.1f} s, "
             "not counted)", "",
             f"**Real-time factor {rtf:.1f}x** (goal >= {GOAL_RTF:g}x on this 2-core machine: "
             f"{'PASS' if rtf >= GOAL_RTF else 'MISS'}).", "",
             "| part | wall | share | per call |", "|---|---|---|---|",
             row("flying (physics, controller, telemetry, events)", r["fly_s"],
                 f"{1000 * r['fly_s'] / max(1.0, s['sim_time_s']):.1f} ms per simulated s"),
             row("camera frames (`capture`)", r["capture_s"], f"{1000 * r['capture_s'] / n:.0f} ms per frame"),
             row("perception (`observe`: detect, localise, fuse)", r["observe_s"],
                 f"{1000 * r['observe_s'] / n:.1f} ms per frame"),
             row("planner steps", r["plan_s"], f"{1000 * s['plan_time_mean_s']:.2f} ms per step"),
             "", f"Mission: PR {s['pr']:.3f}, intrusion {100 * s['intrusion_rate']:.1f}%, exposure "
             f"{100 * s['exposure_rate']:.1f}%, {s['reconfigurations']} camera mode changes, {s['replans']} replans, "
             f"{s['regions_detected_in_flight']} regions detected in flight, {s['detections']} detections in "
             f"{s['frames']} frames."]
    emit_section(args.out, SECTION, "Software in the loop", lines)
    return 0


def add_sil_bench(sub) -> None:
    q = sub.add_parser("sil", help="real-time factor of a full SIL mission (physics + camera + YOLO + planner)",
                       description=__doc__.split("\n\n")[0])
    q.add_argument("--world", default="portland-gateway-100",
                   help="world (default portland-gateway-100; synthetic-100 when no data directory)")
    q.add_argument("--planner", default="scmp", help="planner (default scmp)")
    q.add_argument("--perception", default="yolo", help="yolo | oracle (default yolo)")
    q.add_argument("--control-hz", type=int, default=240, help="controller rate (default 240, as `scmp-sim run`)")
    q.add_argument("--data-dir", default=None, help="data directory (default $SCMP_DATA_DIR)")
    q.add_argument("--cache-dir", default=None, help="mesh cache (default $SCMP_CACHE_DIR or ~/.cache/scmp-sim)")
    q.add_argument("--out", default="BENCHMARKS.md", help="markdown file to update; '-' for none")
    q.set_defaults(func=run_sil_bench)
