"""``scmp-sim bench sil``: real-time factor of a full software-in-the-loop mission.

One SC-MP mission (scmp_sim/mission/loop.py) over portland-gateway-100 (synthetic-100 when the
Portland data directory is not given) with YOLO perception in the loop: physics and flight
control, one camera frame per planning step, detector + localisation + fusion, planner steps,
the flight log to a temporary file. Real-time factor = simulated flight seconds / wall seconds
of the whole mission (take-off included, vehicle and scene construction not). The wall time is
split by timing the ``capture`` and ``observe`` calls (thin wrappers around the vehicle and the
perception) and the planner's own step times; the rest is flying (physics, controller,
telemetry listeners, event publishing). The run is built by :mod:`scmp_sim.assembly`, with the
timing wrappers passed in as its perception and vehicle.

The CPU-thread table (unless ``--no-thread-table``): the same mission flown in fresh processes
under the thread policy (:mod:`scmp_sim.threads`: ``--threads`` all cores, frames split with a
helper process) and under the previous setting (``SCMP_THREAD_POLICY=none``: the libraries' own
thread pools), each alone, alone on one core (the process's CPU affinity set to core 0) and two
side by side (as two sweep workers fly them, each given its share of the cores), in that
order, in one run; real-time factors and their ratios.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

from scmp_sim.bench.report import bench_world, emit_section, log, section_head
import scmp_sim
from scmp_sim import threads
from scmp_sim.errors import UserError
from scmp_sim.outputs.flightlog import FlightLog

if TYPE_CHECKING:
    from scmp_sim.assembly import RunSpec

SECTION = "sil"
TITLE = "Software in the loop"
DESCRIPTION = __doc__.split("\n\n")[0]
#: The real-time factor (simulated s per wall s) a SIL mission must reach on the 2-core machine.
GOAL_RTF = 10.0
#: Issue 24's goals: a lone mission at least this much faster than on one core, and each of
#: two side by side at least this share of a lone one's real-time factor on one core (two
#: missions on two cores can each have one core at most: the lone two-core mission is not
#: reachable for both, so the one-core mission is the fair reference; both ratios are printed).
GOAL_LONE_SPEEDUP = 1.4
GOAL_SIDE_BY_SIDE = 0.9
#: The thread table's settings: label, environment, --threads (None: all), cores (None: all).
SETTINGS = (("policy", {}), ("previous", {"SCMP_THREAD_POLICY": "none"}))


class TimedVehicle:
    """The vehicle with its ``capture`` calls timed, the first one apart (it starts the renderer);
    everything else passes through."""

    def __init__(self, inner) -> None:
        self._inner = inner
        self.capture_s = 0.0
        self.captures = 0
        self.first_capture_s = 0.0

    def capture(self):
        t0 = time.perf_counter()
        try:
            return self._inner.capture()
        finally:
            dt = time.perf_counter() - t0
            self.capture_s += dt
            if self.captures == 0:
                self.first_capture_s = dt
            self.captures += 1

    def __getattr__(self, name):
        return getattr(self._inner, name)


class TimedPerception:
    """The perception with its ``observe`` calls timed (everything else passes through)."""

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


def bench_sil(sc, spec: "RunSpec") -> dict:
    """Fly ``spec``'s mission over ``sc`` once with the flight log to a temporary file; the
    mission summary and the wall seconds by part (setup_s: building the vehicle and scene, not
    in the mission's wall time; capture_s, observe_s, plan_s, fly_s: the rest)."""
    # the simulator (pybullet, numba, trimesh): heavy; `scmp-sim` imports this module to build its parser
    from scmp_sim.assembly import assemble_run, make_run_perception, make_run_vehicle

    per = TimedPerception(make_run_perception(sc, spec))
    t0 = time.perf_counter()
    raw = make_run_vehicle(sc, spec)
    setup = time.perf_counter() - t0
    v = TimedVehicle(raw)
    with tempfile.TemporaryDirectory() as d:
        # closing the run closes the bus (the log flushes), then the vehicle
        with assemble_run(sc, spec, perception=per, vehicle=v,
                          subscribers=[FlightLog(Path(d) / "flight_log.jsonl")]) as run:
            res = run.fly()
    s = res.summary
    plan_s = s["plan_time_mean_s"] * max(1, s["frames"])
    wall = s["wall_time_s"]
    return {"summary": s, "setup_s": setup, "capture_s": v.capture_s, "captures": v.captures,
            "observe_s": per.observe_s, "plan_s": plan_s,
            "fly_s": wall - v.capture_s - per.observe_s - plan_s, "renderer": getattr(raw.renderer, "name", "?"),
            "frames_split": getattr(getattr(raw.renderer, "split", None), "frames_split", 0),
            "torch_threads": threads.torch_threads(1)}


def _child_cmd(args, json_path: Path, threads: int | None) -> list[str]:
    """The command line of one mission of the thread table: this benchmark, the table off,
    its result as JSON."""
    cmd = [sys.executable, "-m", "scmp_sim", "bench", "sil", "--world", args.world, "--planner", args.planner,
           "--perception", args.perception, "--control-hz", str(args.control_hz), "--out", "-",
           "--no-thread-table", "--json", str(json_path)]
    for flag, v in (("--data-dir", args.data_dir), ("--cache-dir", args.cache_dir),
                    ("--threads", threads)):
        if v is not None:
            cmd += [flag, str(v)]
    return cmd


def _affinity(cores):
    """A preexec_fn pinning the child to ``cores`` (None: leave it)."""
    if cores is None:
        return None
    return lambda: os.sched_setaffinity(0, cores)


def _fly_children(args, env_extra: dict, runs: list[tuple[int | None, set | None]]) -> list[dict]:
    """Fly one mission per (threads, cores) of ``runs`` at the same time, each in a fresh
    process; their bench_sil results."""
    # the user's environment, not this process's: it has applied its own thread policy
    # (POOL_ENV, OMP_WAIT_POLICY), which the previous setting's children must not inherit
    env = {**scmp_sim.ENV_AT_IMPORT, **env_extra}
    with tempfile.TemporaryDirectory() as d:
        procs = []
        for i, (n, cores) in enumerate(runs):
            jp = Path(d) / f"r{i}.json"
            procs.append((jp, subprocess.Popen(_child_cmd(args, jp, n), env=env, stdout=subprocess.DEVNULL,
                                               stderr=subprocess.PIPE, text=True, preexec_fn=_affinity(cores))))
        out = []
        for jp, pr in procs:
            _, err = pr.communicate()
            if pr.returncode != 0 or not jp.exists():
                raise UserError(f"bench sil: a thread-table mission failed: {(err or '').strip().splitlines()[-1:]}")
            out.append(json.loads(jp.read_text()))
        return out


def thread_table(args) -> dict:
    """Real-time factors per setting: alone (all cores), alone on core 0, two side by side."""
    have = threads.cores_available()
    res = {}
    for label, env in SETTINGS:
        log(f"  thread table, {label}: alone ...")
        alone = _fly_children(args, env, [(None, None)])[0]
        log(f"  thread table, {label}: alone on one core ...")
        one = _fly_children(args, env, [(1, {min(os.sched_getaffinity(0))})])[0]
        log(f"  thread table, {label}: two side by side ...")
        share = max(1, have // 2)
        pair = _fly_children(args, env, [(share, None), (share, None)])
        res[label] = {"alone": alone, "one_core": one, "pair": pair}
    return res


def _rtf(r: dict) -> float:
    return float(r["summary"]["realtime_factor"] or 0.0)


def thread_lines(t: dict) -> list[str]:
    """The CPU-thread table's markdown."""
    lines = ["", "CPU threads: the mission in fresh processes, real-time factor (median of one run each; the "
             "side-by-side figure is the slower of the two):", "",
             "| setting | alone | alone on one core | two side by side, each | alone / one core | "
             "side by side / one core | side by side / alone | frames split |", "|---|---|---|---|---|---|---|---|"]
    for label, _ in SETTINGS:
        r = t[label]
        a, o, pr = _rtf(r["alone"]), _rtf(r["one_core"]), min(_rtf(x) for x in r["pair"])
        split = r["alone"].get("frames_split", 0)
        lines.append(f"| {label} | {a:.1f}x | {o:.1f}x | {pr:.1f}x | {a / o:.2f} | {pr / o:.2f} | {pr / a:.2f} | "
                     f"{split} of {r['alone']['captures']} |")
    pol = t["policy"]
    a, o, pr = _rtf(pol["alone"]), _rtf(pol["one_core"]), min(_rtf(x) for x in pol["pair"])
    lines += ["", f"Goals (issue 24): alone >= {GOAL_LONE_SPEEDUP:g}x the one-core mission: "
              f"{'PASS' if a / o >= GOAL_LONE_SPEEDUP else 'MISS'} ({a / o:.2f}); each of two side by side >= "
              f"{GOAL_SIDE_BY_SIDE:g}x the one-core mission: {'PASS' if pr / o >= GOAL_SIDE_BY_SIDE else 'MISS'} "
              f"({pr / o:.2f}). Two missions on two cores can each have one core at most, so the one-core mission is "
              "their reference; the last ratio compares them with the lone mission that has both cores."]
    return lines


def run(args) -> int:
    """``scmp-sim bench sil``: options world, planner, perception, control_hz, data_dir,
    cache_dir, out."""
    # the simulator (pybullet, numba) through assembly: heavy, as in bench_sil
    from scmp_sim.assembly import RunSpec

    sc, note = bench_world(args.world, args.data_dir)
    # checks the planner, perception and control rate (one-line UserErrors)
    spec = RunSpec(planner=args.planner, perception=args.perception, link="sim", cache_dir=args.cache_dir,
                   control_hz=args.control_hz)
    log(f"bench sil on {sc.name}{note}: one {args.planner} mission with {args.perception} perception ...")
    r = bench_sil(sc, spec)
    if args.json:
        Path(args.json).write_text(json.dumps(r))
    table = thread_table(args) if args.thread_table else None
    s = r["summary"]
    wall = s["wall_time_s"]
    rtf = s["realtime_factor"] or 0.0

    def row(label: str, sec: float, what: str) -> str:
        return f"| {label} | {sec:.1f} s | {100 * sec / wall:.0f}% | {what} |"

    n = max(1, r["captures"])
    lines = section_head(SECTION, TITLE, "scmp-sim bench sil", "scmp_sim/bench/sil.py") + [
             f"- mission: `{sc.name}`{note}, {s['planner']}, {args.perception} perception (shipped detector, "
             f"{r['torch_threads']} torch thread(s)), controller at {args.control_hz} Hz, renderer {r['renderer']} at 416x416, one frame per "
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
    if table is not None:
        lines += thread_lines(table)
    emit_section(args.out, SECTION, TITLE, lines)
    return 0
