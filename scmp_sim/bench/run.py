"""``scmp-sim bench run``: the main job's wall time and where it goes, beside the previous code path.

The main job is ``scmp-sim run`` on its embedded default (the README's first command): a seeded
synthetic city, YOLO in the loop, the flight log, summary, privacy report, ``view.html`` and
``flight.mp4``. Three measurements, each a fresh Python process (imports included), on the
caches an earlier run left (the mesh cache, numba's compiled flight loop):

* **current** and **previous**: a child process (``python -m scmp_sim.bench.run --child``) that
  does what ``cmd_run`` does, step by step (world, detector, vehicle, the same subscribers, the
  flight, the outputs), with a clock at each step and timers around the parts of every planning
  step. *previous* is the same code rendering and recording as commit cf313ce did: the
  renderer rasterises the ground (``Renderer.fill_ground = False``) in the onboard frames and in
  the chase view, whose ``PreviousChaseCamera`` renders at the 320 x 360 it was made with (no
  smaller internal size) and also computes depth and segmentation it does not use;
  ``PreviousVideoRecorder`` writes a 640 x 360 file with plain ``veryfast`` x264 (RGB frames to
  ffmpeg) at 10 frames per simulated second from the 5 Hz poses (each picture twice) and
  redraws the onboard panel for every frame. *current* writes the 1280 x 720 video ``scmp-sim run`` writes. Both fly the
  same mission (checked: status, steps, flown cells, PR, frames, detections).
* **command**: the real ``scmp-sim run --no-progress`` in a subprocess, its wall time from
  spawn to exit and its first planning step (the first ``frame`` line of its flight log, which
  is flushed line by line, polled every 10 ms).
* with ``--cold``, *current* once more with an empty numba cache and mesh cache: a fresh
  clone's first run, which compiles the flight loop.

Start-up, in wall seconds from the process's spawn: interpreter and imports; the world (the
embedded city, grid and mission); the detector (torch and the weights); the vehicle (meshes from
the cache, the PyBullet scene, the compiled loop's clearance map); take-off, in which the first
camera frame starts the renderer's client; the first planning step (the first frame through
perception). Per step (sums over the flight): flying (physics, controller, events: the rest),
camera frames (``capture``), perception (``observe``), planning, the video (chase view render,
composing, handing frames to ffmpeg's pipe; the chase view also in CPU seconds of this thread),
the HTML view (collecting; writing it is in the closing row), the flight log and report
collectors; and the CPU seconds of the video's ffmpeg, which encodes in a process of its own
(x264 at 1280 x 720 costs about as much CPU as the chase view, beside the mission).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from scmp_sim.bench.report import emit_section, log, section_head
from scmp_sim.errors import UserError

SECTION = "run"
TITLE = "The main job (scmp-sim run)"
DESCRIPTION = __doc__.split("\n\n")[0]
#: The goals on the 2-core machine: the whole command, and its first planning step after start.
GOAL_WALL_S = 30.0
GOAL_FIRST_STEP_S = 8.0
#: --quick: planning steps flown (the mission ends 'timeout' there), for tests.
QUICK_STEPS = 3
MODES = ("previous", "current")
CHILD_TIMEOUT_S = 900


# --- the previous code path (cf313ce) ---------------------------------------------------------

def _previous_classes():
    """PreviousChaseCamera and PreviousVideoRecorder (see the module doc; made on first use:
    they subclass the simulator's and the video's classes, which import pybullet and cv2)."""
    # pybullet, cv2, imageio-ffmpeg: heavy; `scmp-sim` imports this module to build its parser
    import numpy as np

    from scmp_sim.outputs.video import VideoRecorder
    from scmp_sim.sim.chase import ChaseCamera, ChaseSettings

    class PreviousChaseCamera(ChaseCamera):
        """The chase view as cf313ce rendered it: ``Renderer.render`` (the ground rasterised, depth
        linearised, segmentation mapped), at the size it was made with, every pixel rendered (the
        recorder's ``resize`` is ignored: cf313ce's recorder resized the picture instead)."""

        def __init__(self, scene, renderer, size) -> None:
            super().__init__(scene, renderer, size=size, settings=ChaseSettings(render_scale=1.0))

        def resize(self, size) -> None:
            if not hasattr(self, "intrinsics"):
                super().resize(size)

        def __call__(self, sample):
            eye, rot = self.pose(sample)
            pos = np.asarray(sample.position, dtype=float).reshape(3)
            att = np.asarray(sample.attitude, dtype=float).reshape(4)
            rgb, _, _ = self.renderer.render(self.scene, eye, rot, self.intrinsics, uav_pose=(pos, att),
                                             fill_ground=False)
            self.last_render_s = self.renderer.last_render_s
            self.frames += 1
            img = np.ascontiguousarray(rgb)
            if self.settings.ring:
                self._ring(img, eye, rot, pos)
            return img

    class PreviousVideoRecorder(VideoRecorder):
        """The recorder as cf313ce ran it: 640 x 360, plain ``veryfast`` from RGB, ``fps`` frames per
        simulated second whatever the pose rate (repeating pictures), the onboard panel redrawn
        for every frame."""

        def __init__(self, *a, **kw) -> None:
            super().__init__(*a, size=(640, 360), x264_params=(), yuv_in_process=False, match_pose_rate=False, **kw)

        def compose(self, pose):
            self._panel = None
            return super().compose(pose)

    return PreviousChaseCamera, PreviousVideoRecorder


# --- the child: one main job, timed ------------------------------------------------------------

class _Timer:
    """Seconds spent in ``on_event`` of a subscriber (and in its ``close``)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.s = 0.0
        self.close_s = 0.0

    def on_event(self, ev) -> None:
        t0 = time.perf_counter()
        try:
            self.inner.on_event(ev)
        finally:
            self.s += time.perf_counter() - t0

    def close(self) -> None:
        t0 = time.perf_counter()
        try:
            close = getattr(self.inner, "close", None)
            if close is not None:
                close()
        finally:
            self.close_s += time.perf_counter() - t0


class _Marks:
    """Wall seconds since the process was spawned (``t_spawn``: the parent's time.time())."""

    def __init__(self, t_spawn: float) -> None:
        self.t_spawn = t_spawn
        self.at: dict[str, float] = {}

    def __call__(self, name: str) -> None:
        self.at[name] = time.time() - self.t_spawn


class _FirstStep:
    """Marks the first planning step: the first frame event (its frame has been through perception)."""

    def __init__(self, marks: _Marks) -> None:
        self.marks = marks

    def on_event(self, ev) -> None:
        if getattr(ev, "kind", "") == "frame" and "first_step" not in self.marks.at:
            self.marks("first_step")


def _child(mode: str, out_dir: Path, t_spawn: float, quick: bool) -> dict:
    marks = _Marks(t_spawn)
    marks("interpreter")
    # the run's modules, as cmd_run imports them when a run starts (pybullet, numba, trimesh, cv2):
    # the import time is part of what is measured
    from scmp_sim.assembly import RunSpec, assemble_run, check_flyable, make_run_perception, make_run_vehicle
    from scmp_sim.bench.sil import TimedPerception, TimedVehicle
    from scmp_sim.mission.config import MissionConfig
    from scmp_sim.outputs.files import HTML_NAME, LOG_NAME, VIDEO_NAME
    from scmp_sim.outputs.flightlog import FlightLog
    from scmp_sim.outputs.progress import Progress
    from scmp_sim.outputs.report import ReportCollector, write_privacy_report, write_summary
    from scmp_sim.outputs.video import VideoRecorder
    from scmp_sim.outputs.viewer.html import HtmlRecorder
    from scmp_sim.sim.chase import chase_camera
    from scmp_sim.world.defaults import load_world
    marks("imports")

    config = MissionConfig(max_steps=QUICK_STEPS) if quick else MissionConfig()
    spec = RunSpec(planner="scmp", perception="yolo", link="sim", seed=0, config=config)
    sc = load_world(None, None, 0)
    check_flyable(sc)
    marks("world")
    per = TimedPerception(make_run_perception(sc, spec))
    marks("detector")
    out_dir.mkdir(parents=True, exist_ok=True)
    raw = make_run_vehicle(sc, spec)
    vehicle = TimedVehicle(raw)
    marks("vehicle")
    collector = ReportCollector()
    log_t, coll_t = _Timer(FlightLog(out_dir / LOG_NAME)), _Timer(collector)
    html_t = _Timer(HtmlRecorder(out_dir / HTML_NAME, private_areas=sc.private_areas()))
    if mode == "previous":
        raw.renderer.fill_ground = False              # the onboard frames too: the ground rasterised
        chase_cls, rec_cls = _previous_classes()
        chase = chase_cls(raw.scene, raw.renderer, size=(320, 360))
    else:
        rec_cls, chase = VideoRecorder, chase_camera(raw)
    timed_chase = _TimedChase(chase)
    rec = rec_cls(out_dir / VIDEO_NAME, chase=timed_chase, fps=10)     # as cmd_run makes it
    video_t = _Timer(rec)
    subscribers = [_FirstStep(marks), log_t, coll_t, html_t, video_t,
                   Progress(int(sc.mission.budget.t_plan), "bench", enabled=False)]
    with assemble_run(sc, spec, perception=per, vehicle=vehicle, subscribers=subscribers) as run:
        marks("mission_start")
        kids0 = _children_cpu_s()
        res = run.fly()
        marks("mission_end")
    marks("closed")
    encoder_cpu_s = _children_cpu_s() - kids0          # the video's ffmpeg, waited for when the file closed
    write_summary(out_dir, res.summary)
    write_privacy_report(out_dir, collector.records, sc.private_areas())   # as cmd_run, for the camera page's map
    marks("end")
    s = res.summary
    load = raw.scene.load_times
    cells = hashlib.sha256(res.cells.tobytes()).hexdigest()[:16]
    return {
        "mode": mode, "marks": marks.at, "summary": {k: s[k] for k in (
            "status", "steps", "pr", "frames", "detections", "replans", "regions_detected_in_flight",
            "sim_time_s", "wall_time_s", "plan_time_mean_s")},
        "cells": cells,
        "parts": {
            "capture_s": vehicle.capture_s, "captures": vehicle.captures, "first_capture_s": vehicle.first_capture_s,
            "renderer_start_s": float(load.get(f"render:{raw.renderer.name}", 0.0)),
            "observe_s": per.observe_s, "plan_s": s["plan_time_mean_s"] * max(1, s["frames"]),
            "video_s": video_t.s, "video_close_s": video_t.close_s, "chase_s": timed_chase.s,
            "chase_cpu_s": timed_chase.cpu_s, "encoder_cpu_s": encoder_cpu_s,
            "chase_renders": timed_chase.calls, "chase_size": list(getattr(chase, "size", (0, 0))),
            "chase_render_size": list(getattr(chase, "render_size", getattr(chase, "size", (0, 0)))),
            "video_size": list(rec.size),
            "onboard_panels": rec.panels_drawn,
            "video_frames": rec.frames_written, "video_rate": rec.rate,
            "html_s": html_t.s, "html_close_s": html_t.close_s, "log_s": log_t.s + coll_t.s,
        },
        "renderer": raw.renderer.name,
        "video_bytes": (out_dir / VIDEO_NAME).stat().st_size if (out_dir / VIDEO_NAME).exists() else 0,
    }


def _children_cpu_s() -> float:
    """CPU seconds (user + system) of this process's finished, waited-for children: during the
    flight the only one is the video's ffmpeg, which encodes in its own process (on the other
    core, or beside the mission on the same one), so its time is not in the video row."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


class _TimedChase:
    """The chase callable with its calls timed: wall seconds ``s`` and this thread's CPU seconds
    ``cpu_s`` (the render's own work, which other processes on a shared machine do not inflate
    as much as they do the wall time); ``resize`` passes through."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.s = 0.0
        self.cpu_s = 0.0
        self.calls = 0

    def __call__(self, sample):
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return self.inner(sample)
        finally:
            self.s += time.perf_counter() - t0
            self.cpu_s += time.thread_time() - c0
            self.calls += 1

    def resize(self, size) -> None:
        self.inner.resize(size)


def _child_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m scmp_sim.bench.run")
    p.add_argument("--child", choices=MODES, required=True)
    p.add_argument("--out-dir", required=True)
    p.add_argument("--result", required=True)
    p.add_argument("--t-spawn", type=float, required=True)
    p.add_argument("--quick", action="store_true")
    a = p.parse_args(argv)
    r = _child(a.child, Path(a.out_dir), a.t_spawn, a.quick)
    Path(a.result).write_text(json.dumps(r))
    return 0


# --- the parent -------------------------------------------------------------------------------

def _spawn_child(mode: str, work: Path, quick: bool, env: dict | None = None) -> dict:
    d = work / f"{mode}-{len(list(work.iterdir()))}"
    result = d.with_suffix(".json")
    t_spawn = time.time()
    cmd = [sys.executable, "-m", "scmp_sim.bench.run", "--child", mode, "--out-dir", str(d), "--result",
           str(result), "--t-spawn", repr(t_spawn)] + (["--quick"] if quick else [])
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=CHILD_TIMEOUT_S, check=False,
                       env={**os.environ, **(env or {})})
    wall = time.time() - t_spawn
    if r.returncode != 0 or not result.exists():
        tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["no output"]
        raise UserError(f"bench run: the {mode} child failed (exit {r.returncode}): {tail[0]}")
    out = json.loads(result.read_text())
    out["wall_s"] = wall
    return out


def _first_frame_line(proc, logf: Path, t0: float) -> float | None:
    """Wait for ``proc``; seconds from ``t0`` to the first ``frame`` line of the flight log ``logf``
    (None if none came), polled every 10 ms."""
    first, pos = None, 0
    while proc.poll() is None:
        if first is None and logf.exists():
            with open(logf, "rb") as f:
                f.seek(pos)
                chunk = f.read()
            cut = chunk.rfind(b"\n")
            if cut >= 0:
                if b'"kind":"frame"' in chunk[:cut]:
                    first = time.time() - t0
                pos += cut + 1
        time.sleep(0.01)
    proc.wait()
    return first


def _spawn_command(work: Path) -> dict:
    """The real ``scmp-sim run --no-progress`` (a subprocess: this module never imports the CLI)."""
    d = work / f"command-{len(list(work.iterdir()))}"
    logf = d / "flight_log.jsonl"
    t0 = time.time()
    errf = work / f"{d.name}.stderr"
    with open(errf, "w") as err_out:
        proc = subprocess.Popen([sys.executable, "-m", "scmp_sim", "run", "--no-progress", "--out", str(d)],
                                stdout=subprocess.DEVNULL, stderr=err_out)
        first = _first_frame_line(proc, logf, t0)
    wall = time.time() - t0
    err = errf.read_text(errors="replace")
    if proc.returncode != 0 or not (d / "summary.json").exists():
        tail = err.strip().splitlines()[-1:] or ["no output"]
        raise UserError(f"bench run: `scmp-sim run` failed (exit {proc.returncode}): {tail[0]}")
    s = json.loads((d / "summary.json").read_text())
    return {"wall_s": wall, "first_step_s": first, "summary": s}


#: What must be equal between two runs of the same mission (with the flown cells' hash).
SAME_KEYS = ("status", "steps", "pr", "frames", "detections", "replans", "regions_detected_in_flight")


def _same_mission(a: dict, b: dict) -> bool:
    """Whether two runs (child results, or a command's: no cells, its summary) flew the same mission."""
    if "cells" in a and "cells" in b and a["cells"] != b["cells"]:
        return False
    return all(a["summary"][k] == b["summary"][k] for k in SAME_KEYS)


def _med(xs) -> float:
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else float("nan")


def _rows(runs: dict[str, list[dict]]) -> dict[str, dict[str, float]]:
    """Per mode: the medians over repeats of each start-up mark and per-step part."""
    out = {}
    for mode, rs in runs.items():
        if not rs:
            continue

        def m(name):
            return _med([r["marks"].get(name) for r in rs])

        def part(name):
            return _med([r["parts"].get(name) for r in rs])

        row = {
            "wall": _med([r["wall_s"] for r in rs]),
            "first_step": m("first_step"),
            "imports": m("imports"), "interpreter": m("interpreter"),
            "world": m("world") - m("imports"), "detector": m("detector") - m("world"),
            "vehicle": m("vehicle") - m("detector"),
            "takeoff": m("first_step") - m("mission_start"),
            "renderer_start": part("renderer_start_s"), "first_capture": part("first_capture_s"),
            "mission": _med([r["summary"]["wall_time_s"] for r in rs]),
            "closing": m("closed") - m("mission_end"), "outputs": m("end") - m("closed"),
            "capture": part("capture_s"), "observe": part("observe_s"), "plan": part("plan_s"),
            "video": part("video_s"), "chase": part("chase_s"), "html": part("html_s"), "log": part("log_s"),
            "encoder_cpu": part("encoder_cpu_s"), "chase_cpu": part("chase_cpu_s"),
            "html_close": part("html_close_s"), "video_close": part("video_close_s"),
            "chase_renders": part("chase_renders"), "video_frames": part("video_frames"),
            "video_rate": part("video_rate"), "captures": part("captures"),
            "sim_s": _med([r["summary"]["sim_time_s"] for r in rs]),
        }
        row["flying"] = row["mission"] - sum(row[k] for k in ("capture", "observe", "plan", "video", "html", "log"))
        row["chase_ms"] = 1000 * row["chase"] / max(1.0, row["chase_renders"])
        row["chase_cpu_ms"] = 1000 * row["chase_cpu"] / max(1.0, row["chase_renders"])
        for key in ("video_size", "chase_render_size"):       # the same in every run of a mode
            row[key] = "x".join(str(int(v)) for v in rs[0]["parts"].get(key, (0, 0)))
        row["capture_ms"] = 1000 * row["capture"] / max(1.0, row["captures"])
        out[mode] = row
    return out


def _check(args) -> None:
    if args.repeats < 1:
        raise UserError(f"--repeats must be >= 1, got {args.repeats}")
    if args.out != "-" and not Path(args.out).resolve().parent.is_dir():
        raise UserError(f"--out: directory {Path(args.out).parent} does not exist")


def run(args) -> int:
    """``scmp-sim bench run``: options repeats, previous, command, cold, quick, out."""
    _check(args)
    quick = bool(args.quick)
    modes = [m for m in MODES if m == "current" or args.previous]
    runs: dict[str, list[dict]] = {m: [] for m in modes}
    commands: list[dict] = []
    cold: list[dict] = []
    loads: list[float] = []
    with tempfile.TemporaryDirectory(prefix="scmp-bench-run-") as tmp:
        work = Path(tmp)
        for i in range(args.repeats):
            order = modes if i % 2 == 0 else modes[::-1]
            for mode in order:
                loads.append(os.getloadavg()[0])
                log(f"bench run: {mode} code path, run {i + 1} of {args.repeats} ...")
                runs[mode].append(_spawn_child(mode, work, quick))
            if args.command and not quick:
                loads.append(os.getloadavg()[0])
                log(f"bench run: `scmp-sim run`, run {i + 1} of {args.repeats} ...")
                commands.append(_spawn_command(work))
        if args.cold:
            loads.append(os.getloadavg()[0])
            log("bench run: current code path with empty numba and mesh caches (a fresh clone's first run) ...")
            env = {"NUMBA_CACHE_DIR": str(work / "cold-numba"), "SCMP_CACHE_DIR": str(work / "cold-cache")}
            cold.append(_spawn_child("current", work, quick, env))
        loads.append(os.getloadavg()[0])
    rows = _rows(runs)
    ref = runs["current"][0]
    same = all(_same_mission(ref, r) for r in [*[r for rs in runs.values() for r in rs], *commands, *cold])
    lines = section_head(SECTION, TITLE, "scmp-sim bench run", "scmp_sim/bench/run.py")
    lines += _section(rows, commands, cold, same, runs, quick, args.repeats, loads)
    emit_section(args.out, SECTION, TITLE, lines)
    return 0 if same else 1


def _section(rows, commands, cold, same, runs, quick, repeats, loads) -> list[str]:
    """The section's lines after its head: the job, the command's figures, the two tables."""
    prev = rows.get("previous")
    s = runs["current"][0]["summary"]
    what = (f"quick: {QUICK_STEPS} planning steps only" if quick else "the whole flight")
    lines = [f"- job: the embedded default world, SC-MP, YOLO (1 torch thread), renderer "
             f"{runs['current'][0]['renderer']}, flight log, summary, privacy report, view.html and flight.mp4 "
             f"({what}: status {s['status']}, {s['steps']} steps, {s['sim_time_s']:.0f} s simulated); "
             f"each figure the median of {repeats} run(s), each run a fresh process, warm mesh and numba caches; "
             f"1-minute load average {min(loads):.1f} to {max(loads):.1f} during the runs "
             "(the machine is shared: compare the columns, measured side by side)",
             f"- previous = commit cf313ce's rendering and video (the ground rasterised in every frame, the chase "
             f"view with depth and segmentation at 320x360, a 640x360 file at 10 fps from 5 Hz poses, the onboard "
             f"panel redrawn per frame); current = this code (1280x720 at the pose rate). Same mission in "
             f"every run, the command's included (status, steps, flown cells, PR, frames, detections): "
             f"**{'yes' if same else 'NO'}**", ""]
    if commands:
        w = _med([c["wall_s"] for c in commands])
        f = _med([c["first_step_s"] for c in commands])
        lines += [f"**`scmp-sim run`: {w:.1f} s wall, first planning step {f:.1f} s after start** "
                  f"(goals <= {GOAL_WALL_S:g} s: {'PASS' if w <= GOAL_WALL_S else 'MISS'}; "
                  f"<= {GOAL_FIRST_STEP_S:g} s: {'PASS' if f <= GOAL_FIRST_STEP_S else 'MISS'}; "
                  f"median of {len(commands)}).", ""]
    cols = ["previous", "current"] if prev else ["current"]

    def line(label, key, fmt="{:.1f} s", what=""):
        vals = [fmt.format(rows[c][key]) for c in cols]
        return f"| {label} | " + " | ".join(vals) + (f" | {what} |" if what else " | |")

    head = "| | " + " | ".join(cols) + " | |"
    lines += ["Start-up (seconds since the process was spawned, or the step's own time):", "",
              head, "|---|" + "---|" * len(cols) + "---|",
              line("whole job, spawn to exit", "wall"),
              line("first planning step", "first_step"),
              line("interpreter + imports", "imports", what="the run's modules: pybullet, numba, trimesh, cv2, "
                                                           "meshcat"),
              line("world", "world", what="the embedded city, grid, mission"),
              line("detector load", "detector", what="torch import + weights"),
              line("vehicle", "vehicle", what="meshes (cached), PyBullet scene, clearance map"),
              line("take-off to the first planning step", "takeoff", what="includes the first frame"),
              line("renderer start", "renderer_start", fmt="{:.2f} s",
                   what="the render client with the city's visuals, at the first picture"),
              line("first camera frame", "first_capture", fmt="{:.2f} s"),
              line("closing the outputs", "closing", what="view.html written, flight.mp4 finished"),
              "", "Per step (summed over the flight):", "", head, "|---|" + "---|" * len(cols) + "---|",
              line("mission (take-off to landing)", "mission"),
              line("flying", "flying", what="physics, controller, events: the rest"),
              line("camera frames", "capture", what="`capture`, 416x416"),
              line("camera frame per capture", "capture_ms", fmt="{:.1f} ms"),
              line("perception", "observe", what="`observe`: detect, localise, fuse"),
              line("planning", "plan", fmt="{:.2f} s"),
              line("video", "video", what="chase view + composing + encoding"),
              line("... of which the chase view", "chase"),
              line("chase view per render", "chase_ms", fmt="{:.1f} ms"),
              line("... its CPU time per render", "chase_cpu_ms", fmt="{:.1f} ms",
                   what="this thread's, with NUMBA_NUM_THREADS=1 all of it"),
              line("video encoder (ffmpeg), CPU", "encoder_cpu", what="x264 in its own process: CPU seconds, "
                                                                      "not in the rows above"),
              line("chase renders", "chase_renders", fmt="{:.0f}"),
              line("video frames written", "video_frames", fmt="{:.0f}"),
              line("video frame size", "video_size", fmt="{}", what="width x height, px"),
              line("chase view rendered at", "chase_render_size", fmt="{}",
                   what="px, scaled up to its panel (half the video's width, its height)"),
              line("video frame rate", "video_rate", fmt="{:g} fps"),
              line("HTML view (collecting)", "html"),
              line("flight log + report", "log")]
    if cold:
        c = cold[0]
        m = c["marks"]
        lines += ["", f"A fresh clone's first run (empty numba and mesh caches, current code): "
                      f"{c['wall_s']:.1f} s wall, first planning step {m['first_step']:.1f} s after start; "
                      f"the vehicle (meshes built) {m['vehicle'] - m['detector']:.1f} s, take-off to the first "
                      f"planning step {m['first_step'] - m['mission_start']:.1f} s: numba compiles the flight loop "
                      "there, once (into `__pycache__`; later runs load it)."]
    return lines


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
