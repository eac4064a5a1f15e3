"""``scmp-sim run``: fly one closed-loop software-in-the-loop mission in the simulator.

The PyBullet M100 flies WORLD's mission; each planning step its camera frame goes through
perception (YOLO + localisation + fusion, or the ground-truth oracle), the planner replans and
reconfigures the camera (scmp_sim/mission/loop.py). Outputs in the output directory:
``flight_log.jsonl`` (every event, one JSON line each, flushed per line), ``summary.json``,
``privacy_report.json`` and ``privacy_report.html``, and, where the viewer modules are present,
``view.html`` (static animated 3-D view) and ``flight.mp4`` (chase + gimbal video). The run itself
is assembled by :mod:`scmp_sim.assembly`.

``--html FILE`` / ``--record FILE`` under ``--out DIR`` are written there, their directories
created as needed (``--out run --html run/views/run.html``); elsewhere a file's directory must
exist.

Over ``--link mavlink`` without ``--video`` the aircraft has no camera images: ``--perception
oracle`` flies on the pose from telemetry (what one checks first with a real aircraft); YOLO
needs ``--video`` and is refused before anything connects.

Without WORLD it flies the embedded default: a seeded synthetic 500 m x 500 m city (as
``scmp-sim plan``'s default) crossed corner to corner 15 m up (grid layer 1, where the houses'
risk spheres reach and the nadir camera sees them), ER 0.3, with YOLO in the loop.
"""

from __future__ import annotations

import argparse
import functools
import math
import sys
from pathlib import Path

from scmp_sim import threads
from scmp_sim.cli import options
from scmp_sim.cli.worlds import load_world
from scmp_sim.command_defaults import FLIGHT
from scmp_sim.errors import UserError
from scmp_sim.mission.config import MissionConfig
from scmp_sim.outputs.files import HTML_NAME, LOG_NAME, VIDEO_NAME, MadeDirs, pick_out_dir
from scmp_sim.outputs.flightlog import FlightLog
from scmp_sim.outputs.progress import Progress
from scmp_sim.outputs.report import NoiseContext, ReportCollector, screen_summary, write_privacy_report, write_summary
from scmp_sim.vehicle.acoustics import load_noise
from scmp_sim.world.noise import level_at_nearest_yard
from scmp_sim.world.risk_model import risk_model_traits


def _check_options(args) -> None:
    if args.meshcat and args.headless:
        raise UserError("--meshcat and --headless exclude each other")
    if not (args.pace >= 0 and math.isfinite(args.pace)):
        raise UserError(f"--pace must be >= 0 simulated seconds per wall second, got {args.pace}")
    if not (args.pose_hz > 0 and args.pose_hz <= 240):
        raise UserError(f"--pose-hz must be in (0, 240], got {args.pose_hz}")
    out = Path(args.out).resolve() if args.out else None
    for flag, v in (("--html", args.html), ("--record", args.record)):
        if not v:
            continue
        parent = Path(v).parent
        if out is not None and parent.resolve().is_relative_to(out):
            continue                          # made with --out (_make_parents), before anything flies
        if not parent.is_dir():
            what = "is not a directory" if parent.exists() else "does not exist"
            raise UserError(f"{flag}: directory {parent} {what} (only directories under --out are created)")


def noise_hud(sc) -> dict:
    """The video HUD's noise line for scenario ``sc``: the level at the nearest yard of each pose
    (:func:`scmp_sim.world.noise.level_at_nearest_yard`, picklable for the video's own process)
    and the rated limit at the mission's time of day; nothing for a world without yards."""
    yards = sc.private_areas()
    if yards is None:
        return {}
    return {"noise_at": functools.partial(level_at_nearest_yard, areas=yards),
            "noise_limit_dba": load_noise().rated_limit_dba(sc.time_of_day)}


def _make_parents(paths: dict[str, Path | None], made: MadeDirs) -> None:
    """Create the directories of output files (``--html``/``--record`` under ``--out``, recorded
    in ``made``); a one-line UserError naming the flag if one cannot be made (a file in the way)."""
    for flag, path in paths.items():
        if path is None or path.parent.is_dir():
            continue
        try:
            made.make(path.parent)
        except OSError as e:
            raise UserError(f"{flag}: cannot create the directory {path.parent}: {e.strerror or e}") from None


def cmd_run(args) -> int:
    """``scmp-sim run``; a run that fails before writing anything takes back the output
    directories it made (:class:`MadeDirs`), one that fails after writing keeps what it wrote."""
    made = MadeDirs()
    try:
        return _run(args, made)
    except BaseException:
        made.discard_empty()
        raise


def _run(args, made: MadeDirs) -> int:
    # the flying machinery (pybullet, numba, trimesh, pymavlink, cv2) loads only when a run starts:
    # every `scmp-sim` command builds this parser
    from scmp_sim.assembly import RunSpec, assemble_run, check_flyable, make_run_perception, video_recorder
    from scmp_sim.outputs.viewer.html import HtmlRecorder

    spec = RunSpec(planner=args.planner, perception=args.perception, link=args.link, connect=args.connect,
                   video=args.video, signing_key=args.signing_key, connect_timeout_s=args.connect_timeout,
                   cache_dir=args.cache_dir,
                   control_hz=args.control_hz, renderer=args.renderer, weights=args.weights, seed=args.seed,
                   exploration_rate=args.exploration_rate,
                   config=MissionConfig(couple_camera=not args.decouple_camera, pose_hz=args.pose_hz))
    _check_options(args)
    sc = load_world(args.world, args.data_dir, args.seed if not args.world else 0, risk_model=args.risk_model,
                    sensing=args.sensing, **options.noise_kwargs(args))
    check_flyable(sc)
    name = f"{sc.name}-{spec.planner.lower()}-{spec.perception}-seed{args.seed}"
    perception = make_run_perception(sc, spec)
    out = pick_out_dir(args.out, name, args.force, made)
    html_path = Path(args.html) if args.html else (None if args.no_html else out / HTML_NAME)
    video_path = Path(args.record) if args.record else (None if args.no_video else out / VIDEO_NAME)
    _make_parents({"--html": html_path, "--record": video_path}, made)
    # with more than one core, the video and its chase view get a process of their own beside the
    # flight, and the flight's frames are rendered here whole (a frame helper beside them would
    # make three busy processes on two cores)
    video_apart = video_path is not None and threads.POLICY is not None and threads.POLICY.parallel
    if video_apart:
        spec = spec.with_(split_render=False)
    if args.meshcat:
        # meshcat (zmq, tornado): heavy, only for a live view
        from scmp_sim.outputs.viewer.meshcat_view import MeshcatView

    files = [out / LOG_NAME]
    collector = ReportCollector()
    with assemble_run(sc, spec, perception=perception) as run:
        run.subscribe(FlightLog(out / LOG_NAME))
        run.subscribe(collector)
        if html_path is not None:
            run.subscribe(HtmlRecorder(html_path, private_areas=sc.private_areas()))
            files.append(html_path)
        if video_path is not None:
            run.subscribe(video_recorder(run.vehicle, video_path, separate=video_apart, fps=10, **noise_hud(sc)))
            files.append(video_path)
        view = None
        if args.meshcat:
            view = MeshcatView(host=args.host, port=args.port, pace=args.pace or None, private_areas=sc.private_areas())
            run.subscribe(view)
            print(f"meshcat view: {getattr(view, 'url', '?')}", file=sys.stderr, flush=True)
        run.subscribe(Progress(int(sc.mission.budget.t_plan), f"{sc.name} {spec.planner}",
                               enabled=not args.no_progress))
        res = run.fly()
        if view is not None and args.hold:
            print(f"the run is over; meshcat view still at {view.url} (Ctrl-C to end)", file=sys.stderr, flush=True)
            view.hold()
    # leaving the block closed the bus (log flushed, HTML view written, video finished) and the vehicle
    write_summary(out, res.summary)
    # the yards for the HTML report's map of a model without r_high spheres (the camera model's)
    areas = None if risk_model_traits(sc.risk_model).r_high_spheres else sc.private_areas()
    # what the yards heard, measured whatever the run planned with (the noise model's physics)
    yards = sc.private_areas()
    noise = None if yards is None else NoiseContext(yards, sc.time_of_day, sc.noise_model)
    pj, ph = write_privacy_report(out, collector.records, areas, noise)
    files[1:1] = [out / "summary.json", pj, ph]
    files = [f for f in files if f.exists()]
    print(screen_summary(res.summary, out, files))
    return 0 if res.reached else 1


def register(sub) -> None:
    p = sub.add_parser("run", help="fly one closed-loop SIL mission (physics + camera + perception + planner)",
                       description=__doc__.split("\n\n")[0],
                       epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    options.world_arg(p)
    options.risk_model(p, FLIGHT)
    options.noise(p, FLIGHT)
    options.sensing(p, FLIGHT)
    options.planner(p, FLIGHT)
    options.perception(p, FLIGHT)
    p.add_argument("--seed", type=int, default=0, help="seed of the prior-map draw (and of the default world)")
    p.add_argument("--exploration-rate", type=float, default=None,
                   help="share ER of private regions known before flight (default the world's)")
    p.add_argument("--out", default=None, help="output directory (default a new out/run/<world>-<planner>-...)")
    p.add_argument("--force", action="store_true", help="overwrite a run already in --out")
    options.link(p, FLIGHT)
    p.add_argument("--connect", default=None,
                   help="--link mavlink: connection string, e.g. udpin:127.0.0.1:14550, tcp:host:5760, "
                        "/dev/ttyUSB0,57600")
    p.add_argument("--video", default=None,
                   help="--link mavlink: camera stream URL or device for perception (e.g. the SITL's "
                        "http://127.0.0.1:5800/video.mjpg); yolo needs it, the oracle flies without it on the pose "
                        "from telemetry")
    p.add_argument("--signing-key", default=None, help="--link mavlink: MAVLink 2 signing key file")
    options.connect_timeout(p)
    p.add_argument("--headless", action="store_true", help="no live view (the default without --meshcat)")
    p.add_argument("--meshcat", action="store_true", help="live meshcat view in the browser")
    p.add_argument("--host", default="127.0.0.1", help="meshcat server interface (default 127.0.0.1 only)")
    p.add_argument("--port", type=int, default=None, help="meshcat server port (default: meshcat's choice)")
    p.add_argument("--pace", type=float, default=1.0,
                   help="--meshcat: simulated seconds per wall second while the view is open, so it can be "
                        "watched (default 1 = real time; 0 = as fast as the simulator runs)")
    p.add_argument("--no-hold", dest="hold", action="store_false",
                   help="--meshcat: close the view when the flight ends (default: keep serving until Ctrl-C)")
    p.add_argument("--html", default=None, metavar="FILE",
                   help=f"static HTML view (default OUT/{HTML_NAME}; under --out its directories are made)")
    p.add_argument("--no-html", action="store_true", help="no static HTML view")
    p.add_argument("--record", default=None, metavar="FILE",
                   help=f"H.264 MP4 video (default OUT/{VIDEO_NAME}; under --out its directories are made)")
    p.add_argument("--no-video", action="store_true", help="no video")
    p.add_argument("--decouple-camera", action="store_true",
                   help="keep the gimbal nominal (perception always sees through the nominal camera)")
    p.add_argument("--pose-hz", type=float, default=5.0, help="pose samples per second in the log (default 5)")
    p.add_argument("--control-hz", type=int, default=240,
                   help="flight controller rate, a divisor of the 240 Hz physics (default 240: the compiled "
                        "flight loop; a lower rate runs the PyBullet-integrated reference loop)")
    p.add_argument("--renderer", default=None, help="camera renderer: auto | tiny | egl (default auto)")
    p.add_argument("--weights", default=None, help="detector weights (default the shipped perception/weights/buildings.pt)")
    options.world_dirs(p)
    options.no_progress(p)
    options.threads(p)
    p.set_defaults(func=cmd_run)
