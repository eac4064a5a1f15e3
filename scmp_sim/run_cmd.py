"""``scmp-sim run``: fly one closed-loop software-in-the-loop mission in the simulator.

The PyBullet M100 flies WORLD's mission; each planning step its camera frame goes through
perception (YOLO + localisation + fusion, or the ground-truth oracle), the planner replans and
reconfigures the camera (scmp_sim/mission.py). Outputs in the output directory:
``flight_log.jsonl`` (every event, one JSON line each, flushed per line), ``summary.json``,
``privacy_report.json`` and ``privacy_report.html``, and, where the viewer modules are present,
``view.html`` (static animated 3-D view) and ``flight.mp4`` (chase + gimbal video).

Without WORLD it flies the embedded default: a seeded synthetic 500 m x 500 m city (as
``scmp-sim plan``'s default) crossed corner to corner 15 m up (grid layer 1, where the houses'
risk spheres reach and the nadir camera sees them), ER 0.3, with YOLO in the loop.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from .cli import UserError

PERCEPTIONS = ("yolo", "oracle")
DEFAULT_LAYER = 1
DEFAULT_ER = 0.3    # the paper's Table I low exploration rate: a third of the regions found online
LOG_NAME = "flight_log.jsonl"
HTML_NAME = "view.html"
VIDEO_NAME = "flight.mp4"


def default_world_data(seed: int = 0) -> dict:
    """The embedded default world: ``scmp-sim plan``'s synthetic city, flown on layer 1."""
    from .plan_cmd import default_mission_data

    d = default_mission_data(seed)
    d["name"] = f"synthetic-default-{seed}"
    d["grid"]["start"] = [0, 0, DEFAULT_LAYER]
    d["grid"]["goal"] = [49, 49, DEFAULT_LAYER]
    d["mission"]["exploration_rate"] = DEFAULT_ER
    return d


def load_world(world: str | None, data_dir: str | None, seed: int = 0):
    """The scenario of WORLD (a name under worlds/ or a file), or the embedded default."""
    from .world.city import WorldDataError
    from .world.scenario import load_scenario, scenario_from_dict

    try:
        if world and world != "default":
            return load_scenario(world, data_dir)
        return scenario_from_dict(default_world_data(seed), "default",
                                  f"<embedded synthetic city, seed {seed}, layer {DEFAULT_LAYER}>", None)
    except WorldDataError as e:
        raise UserError(str(e)) from None


def make_perception(kind: str, scenario, weights: str | None = None, conf: float | None = None):
    """'yolo': DetectorPerception over the shipped detector (perception/weights/buildings.pt) at
    ``conf`` (default the weights file's operating threshold);
    'oracle': OraclePerception (the grid model's view radius)."""
    kind = kind.lower()
    if kind == "oracle":
        from .perception_oracle import OraclePerception

        return OraclePerception(scenario)
    if kind != "yolo":
        raise UserError(f"unknown perception {kind!r}; choose from {', '.join(PERCEPTIONS)}")
    if scenario.grid is None:
        raise UserError(f"world {scenario.name} has no grid map for localisation")
    from perception.api import DetectorPerception
    from perception.detector import Detector
    from perception.weights import WeightsError

    from .perception_cmd import DEFAULT_WEIGHTS

    path = Path(weights) if weights else DEFAULT_WEIGHTS
    try:
        det = Detector(path, conf=conf, threads=1)
    except (WeightsError, OSError, ValueError) as e:
        raise UserError(f"detector weights {path}: {e}") from None
    return DetectorPerception(det, scenario.grid)


def make_vehicle(scenario, cache_dir: str | None, control_hz: int | None, renderer: str | None = None, *,
                 link: str = "sim", connect: str | None = None, video: str | None = None,
                 signing_key: str | None = None):
    """The vehicle to fly: the simulator (``link='sim'``) or a MAVLink aircraft (``'mavlink'``,
    a real one or `scmp-sim sitl`) on ``connect``, camera frames from ``video``."""
    from .mavlink import open_vehicle
    from .vehicle import VehicleError

    if scenario.city is None and link == "sim":
        raise UserError(f"world {scenario.name} is a pure grid world with no city to fly in; "
                        "use `scmp-sim plan` for it")
    kw = {"signing_key": signing_key} if signing_key else {}
    if signing_key and link != "mavlink":
        raise UserError("--signing-key is for --link mavlink")
    try:
        return open_vehicle(link, scenario, connect=connect, video=video, cache_dir=cache_dir,
                            control_hz=control_hz, renderer=renderer, **kw)
    except VehicleError as e:
        raise UserError(str(e)) from None


class Progress:
    """tqdm bar on stderr over the planning steps (a bus subscriber)."""

    def __init__(self, total: int, desc: str, enabled: bool = True) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, desc=desc, unit="step", file=sys.stderr, disable=not enabled, leave=False,
                        dynamic_ncols=True)

    def on_event(self, ev) -> None:
        if ev.kind == "step":
            self.bar.update(1)
            self.bar.set_postfix_str(f"t {ev.t:.0f} s, PR {ev.risk_total:.2f}, {ev.camera_mode}", refresh=False)
        elif ev.kind == "run_ended":
            self.bar.close()

    def close(self) -> None:
        self.bar.close()


def pick_out_dir(out: str | None, name: str, force: bool) -> Path:
    """The output directory: --out DIR (refused if it holds a run, unless --force), or a fresh
    out/run/NAME[-k] that never overwrites an earlier run."""
    if out:
        d = Path(out)
        if d.exists() and not d.is_dir():
            raise UserError(f"--out {d} exists and is not a directory")
        if d.is_dir() and (d / LOG_NAME).exists() and not force:
            raise UserError(f"--out {d} already holds a run ({LOG_NAME}); pass --force to overwrite it "
                            "or choose another directory")
    else:
        base = Path("out") / "run" / name
        d, k = base, 1
        while d.exists() and any(d.iterdir()):
            k += 1
            d = base.with_name(f"{base.name}-{k}")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot create the output directory {d}: {e.strerror or e}") from None
    if not os.access(d, os.W_OK):
        raise UserError(f"cannot write to the output directory {d}")
    return d


def _fmt(v, nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def screen_summary(s: dict, out: Path, files: list[Path]) -> str:
    lines = [f"{s['world']}: {s['planner']} with {s['perception']} perception, seed {s['seed']}: "
             f"{s['status'].upper()}" + (f" ({s['detail']})" if s.get("detail") else ""),
             f"  steps {s['steps']} of T_plan {s['t_plan']:g}; completion {_fmt(s['completion_time_s'], 1)} s "
             f"(budget {s['time_budget_s']:.0f} s + {s['time_allowance_s']:.0f} s allowance: "
             f"{'within' if s['within_budget'] else 'NOT within'})",
             f"  PR {_fmt(s['pr'], 3)}   intrusion {100 * s['intrusion_rate']:.1f}%   exposure "
             f"{100 * s['exposure_rate']:.1f}%   reconfigured {100 * s['reconfiguration_rate']:.1f}% "
             f"({s['reconfigurations']} mode changes)   replans {s['replans']}",
             f"  regions {s['regions']}: {s['regions_known_before_flight']} known before flight, "
             f"{s['regions_detected_in_flight']} detected in flight ({s['extra_regions']} extra believed); "
             f"{s['frames']} frames, {s['detections']} detections",
             f"  crash: {'YES' if s['crashed'] else 'no'}   sim {s['sim_time_s']:.1f} s in {s['wall_time_s']:.1f} s "
             f"wall: {_fmt(s['realtime_factor'], 1)}x real time",
             f"  outputs in {out}/: " + ", ".join(p.name for p in files)]
    if s.get("event_errors"):
        lines.append("  subscriber errors: " + "; ".join(s["event_errors"]))
    return "\n".join(lines)


def cmd_run(args) -> int:
    from .events import EventBus
    from .flightlog import FlightLog
    from .mission import MissionConfig, MissionError, planner_name, run_mission
    from .report import ReportCollector, write_privacy_report, write_summary

    try:
        pname = planner_name(args.planner)
    except MissionError as e:
        raise UserError(str(e)) from None
    if args.perception.lower() not in PERCEPTIONS:
        raise UserError(f"--perception must be one of {', '.join(PERCEPTIONS)}, got {args.perception!r}")
    if args.meshcat and args.headless:
        raise UserError("--meshcat and --headless exclude each other")
    if not (args.pace >= 0 and math.isfinite(args.pace)):
        raise UserError(f"--pace must be >= 0 simulated seconds per wall second, got {args.pace}")
    if args.exploration_rate is not None and not (0.0 <= args.exploration_rate <= 1.0):
        raise UserError(f"--exploration-rate must be in [0, 1], got {args.exploration_rate}")
    if args.control_hz is not None and (args.control_hz < 1 or 240 % args.control_hz):
        raise UserError(f"--control-hz must divide the 240 Hz physics rate, got {args.control_hz}")
    if not (args.pose_hz > 0 and args.pose_hz <= 240):
        raise UserError(f"--pose-hz must be in (0, 240], got {args.pose_hz}")
    for flag, v in (("--html", args.html), ("--record", args.record)):
        if v and Path(v).parent != Path("") and not Path(v).parent.is_dir():
            raise UserError(f"{flag}: directory {Path(v).parent} does not exist")
    sc = load_world(args.world, args.data_dir, args.seed if not args.world else 0)
    if sc.city is None:
        raise UserError(f"world {sc.name} is a pure grid world with no city to fly in; use `scmp-sim plan` for it")
    name = f"{sc.name}-{pname.lower()}-{args.perception.lower()}-seed{args.seed}"
    perception = make_perception(args.perception, sc, args.weights)
    out = pick_out_dir(args.out, name, args.force)

    html_path = Path(args.html) if args.html else (None if args.no_html else out / HTML_NAME)
    video_path = Path(args.record) if args.record else (None if args.no_video else out / VIDEO_NAME)
    notes = []
    # the viewer modules, imported before anything is started or written
    from .sim.chase import chase_camera
    from .video import VideoRecorder
    from .viewer.html import HtmlRecorder
    if args.meshcat:
        from .viewer.meshcat_view import MeshcatView

    vehicle = make_vehicle(sc, args.cache_dir, args.control_hz, args.renderer, link=args.link,
                           connect=args.connect, video=args.video, signing_key=args.signing_key)
    bus = EventBus()
    files = [out / LOG_NAME]
    try:
        bus.subscribe(FlightLog(out / LOG_NAME))
        collector = ReportCollector()
        bus.subscribe(collector)
        if html_path is not None:
            bus.subscribe(HtmlRecorder(html_path))
            files.append(html_path)
        if video_path is not None:
            bus.subscribe(VideoRecorder(video_path, chase=chase_camera(vehicle), fps=10))
            files.append(video_path)
        view = None
        if args.meshcat:
            view = MeshcatView(host=args.host, port=args.port, pace=args.pace or None)
            bus.subscribe(view)
            print(f"meshcat view: {getattr(view, 'url', '?')}", file=sys.stderr, flush=True)
        for n in notes:
            print(f"scmp-sim run: {n}", file=sys.stderr)
        budget = int(sc.mission.budget.t_plan)
        prog = Progress(budget, f"{sc.name} {pname}", enabled=not args.no_progress)
        bus.subscribe(prog)
        cfg = MissionConfig(couple_camera=not args.decouple_camera, pose_hz=args.pose_hz)
        try:
            res = run_mission(sc, vehicle, perception, pname, bus, seed=args.seed,
                              exploration_rate=args.exploration_rate, config=cfg,
                              perception_name=args.perception.lower(), world_name=sc.name)
        except MissionError as e:
            raise UserError(str(e)) from None
        if view is not None and args.hold:
            print(f"the run is over; meshcat view still at {view.url} (Ctrl-C to end)", file=sys.stderr, flush=True)
            view.hold()
    finally:
        bus.close()          # flushes the log, writes the HTML view, finishes the video
        vehicle.close()
    write_summary(out, res.summary)
    pj, ph = write_privacy_report(out, collector.records)
    files[1:1] = [out / "summary.json", pj, ph]
    files = [f for f in files if f.exists()]
    print(screen_summary(res.summary, out, files))
    return 0 if res.reached else 1


def register(sub) -> None:
    p = sub.add_parser("run", help="fly one closed-loop SIL mission (physics + camera + perception + planner)",
                       description=__doc__.split("\n\n")[0],
                       epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("world", nargs="?", metavar="WORLD",
                   help="a world name under worlds/ or a world file; default (or 'default'): an embedded synthetic city")
    p.add_argument("--planner", default="scmp", help="scmp | pp | sc | exact | exact-nocam (default scmp)")
    p.add_argument("--perception", default="yolo", help="yolo | oracle (default yolo)")
    p.add_argument("--seed", type=int, default=0, help="seed of the prior-map draw (and of the default world)")
    p.add_argument("--exploration-rate", type=float, default=None,
                   help="share ER of private regions known before flight (default the world's)")
    p.add_argument("--out", default=None, help="output directory (default a new out/run/<world>-<planner>-...)")
    p.add_argument("--force", action="store_true", help="overwrite a run already in --out")
    p.add_argument("--link", default="sim", choices=("sim", "mavlink"),
                   help="sim: the PyBullet M100 (default); mavlink: a MAVLink aircraft on --connect (a real one, "
                        "or `scmp-sim sitl`), the same mission code")
    p.add_argument("--connect", default=None,
                   help="--link mavlink: connection string, e.g. udpin:127.0.0.1:14550, tcp:host:5760, "
                        "/dev/ttyUSB0,57600")
    p.add_argument("--video", default=None,
                   help="--link mavlink: camera stream URL or device for perception (e.g. the SITL's "
                        "http://127.0.0.1:5800/video.mjpg)")
    p.add_argument("--signing-key", default=None, help="--link mavlink: MAVLink 2 signing key file")
    p.add_argument("--headless", action="store_true", help="no live view (the default without --meshcat)")
    p.add_argument("--meshcat", action="store_true", help="live meshcat view in the browser")
    p.add_argument("--host", default="127.0.0.1", help="meshcat server interface (default 127.0.0.1 only)")
    p.add_argument("--port", type=int, default=None, help="meshcat server port (default: meshcat's choice)")
    p.add_argument("--pace", type=float, default=1.0,
                   help="--meshcat: simulated seconds per wall second while the view is open, so it can be "
                        "watched (default 1 = real time; 0 = as fast as the simulator runs)")
    p.add_argument("--no-hold", dest="hold", action="store_false",
                   help="--meshcat: close the view when the flight ends (default: keep serving until Ctrl-C)")
    p.add_argument("--html", default=None, metavar="FILE", help=f"static HTML view (default OUT/{HTML_NAME})")
    p.add_argument("--no-html", action="store_true", help="no static HTML view")
    p.add_argument("--record", default=None, metavar="FILE", help=f"H.264 MP4 video (default OUT/{VIDEO_NAME})")
    p.add_argument("--no-video", action="store_true", help="no video")
    p.add_argument("--decouple-camera", action="store_true",
                   help="keep the gimbal nominal (perception always sees through the nominal camera)")
    p.add_argument("--pose-hz", type=float, default=5.0, help="pose samples per second in the log (default 5)")
    p.add_argument("--control-hz", type=int, default=240,
                   help="flight controller rate, a divisor of the 240 Hz physics (default 240: the compiled "
                        "flight loop; a lower rate runs the PyBullet-integrated reference loop)")
    p.add_argument("--renderer", default=None, help="camera renderer: auto | tiny | egl (default auto)")
    p.add_argument("--weights", default=None, help="detector weights (default the shipped perception/weights/buildings.pt)")
    p.add_argument("--data-dir", default=None, help="data directory for real-city worlds (default $SCMP_DATA_DIR)")
    p.add_argument("--cache-dir", default=None, help="mesh cache (default $SCMP_CACHE_DIR or ~/.cache/scmp-sim)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)
