"""``scmp-sim sitl [WORLD]``: the PyBullet M100 as a MAVLink 2 vehicle (ArduPilot Copter style).

Steps the simulation in (scaled) real time behind a MAVLink endpoint (scmp_sim/mavlink/sitl.py)
and serves its gimbal camera as MJPEG over HTTP, so that a ground station, MAVSDK, or
``scmp-sim run WORLD --link mavlink --connect udpin:127.0.0.1:14550 --video URL`` can fly it.
Everything binds 127.0.0.1 unless told otherwise. Runs until Ctrl-C (or ``--duration``).
"""

from __future__ import annotations

import argparse
import time

from scmp_sim.cli import options
from scmp_sim.cli.worlds import load_world
from scmp_sim.errors import UserError


def cmd_sitl(args) -> int:
    # pybullet and pymavlink: heavy, loaded only when the endpoint starts (see cli/run.py)
    from scmp_sim.assembly import check_flyable, open_vehicle
    from scmp_sim.mavlink.signing import load_key, write_key
    from scmp_sim.mavlink.sitl import SitlConfig, SitlEndpoint

    if not (args.speed > 0):
        raise UserError(f"--speed must be > 0, got {args.speed}")
    if not (args.failsafe_timeout > 0):
        raise UserError(f"--failsafe-timeout must be > 0 s, got {args.failsafe_timeout}")
    if not (args.video_fps > 0):
        raise UserError(f"--video-fps must be > 0, got {args.video_fps}")
    if args.duration is not None and not (args.duration > 0):
        raise UserError(f"--duration must be > 0 s, got {args.duration}")
    resolution = None
    if args.resolution:
        try:
            w, h = (int(x) for x in args.resolution.lower().split("x"))
            assert w > 0 and h > 0
            resolution = (w, h)
        except (ValueError, AssertionError):
            raise UserError(f"--resolution must be WxH, e.g. 416x416, got {args.resolution!r}") from None
    key = None
    if args.new_key:
        key = write_key(args.new_key)
    elif args.signing_key:
        key = load_key(args.signing_key)
    sc = load_world(args.world, args.data_dir, args.seed)
    check_flyable(sc)
    cfg = SitlConfig(connect=args.connect, speed=args.speed, failsafe_timeout_s=args.failsafe_timeout,
                     failsafe_action=args.failsafe, rtl_alt_m=args.rtl_alt, fence_margin_m=args.fence_margin,
                     signing_key=key, video_port=None if args.no_video else args.video_port,
                     video_bind=args.video_bind, video_fps=args.video_fps, sysid=args.sysid)
    kw = {"resolution": resolution} if resolution else {}
    vehicle = open_vehicle("sim", sc, cache_dir=args.cache_dir, control_hz=args.control_hz, renderer=args.renderer,
                           **kw)
    try:
        ep = SitlEndpoint(sc, cfg, vehicle=vehicle)
    except BaseException:
        vehicle.close()
        raise
    try:
        host, port = ep.address
        print(f"scmp-sim sitl: world {sc.name}, MAVLink 2 endpoint {ep.spec} (socket {host}:{port}), "
              f"sysid {cfg.sysid}, speed x{cfg.speed:g}" + (", signed" if key else ""), flush=True)
        if ep.video_url:
            print(f"scmp-sim sitl: camera {ep.video_url}", flush=True)
        print(f"scmp-sim sitl: failsafe {cfg.failsafe_action} after {cfg.failsafe_timeout_s:g} s without a GCS "
              f"heartbeat; RTL altitude {ep.rtl_alt:.0f} m; fence = the world's grid", flush=True)
        ep.start()
        t0 = time.monotonic()
        next_status = t0 + args.status_every
        while ep._thread is not None and ep._thread.is_alive():
            now = time.monotonic()
            if args.duration is not None and now - t0 >= args.duration:
                break
            if args.status_every > 0 and now >= next_status and not args.quiet:
                next_status += args.status_every
                tr = ep.truth()
                print(f"t {tr.t:7.1f} s  {tr.mode:9s} {'armed' if tr.armed else 'disarmed':8s} "
                      f"pos ({tr.position[0]:.1f}, {tr.position[1]:.1f}, {tr.position[2]:.1f}) m  "
                      f"{ep.stats.datagrams} datagrams, {ep.stats.dropped} dropped", flush=True)
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        ep.close()
        print(f"scmp-sim sitl: {ep.stats.summary()}", flush=True)
    return 0


def register(sub) -> None:
    p = sub.add_parser("sitl", help="the simulated M100 as a MAVLink 2 vehicle (ArduPilot Copter style), "
                                    "with its camera as an MJPEG stream",
                       description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("world", nargs="?", metavar="WORLD", help="a world name or file (default: the embedded city)")
    p.add_argument("--connect", default="udpout:127.0.0.1:14550",
                   help="udpout:HOST:PORT (send to a ground station, default udpout:127.0.0.1:14550) or "
                        "udpin:HOST:PORT (listen)")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second (default 1.0)")
    p.add_argument("--failsafe", choices=("rtl", "land", "none"), default="rtl",
                   help="what the vehicle does when the ground station's heartbeat is gone (default rtl)")
    p.add_argument("--failsafe-timeout", type=float, default=2.0, help="seconds without a GCS heartbeat (default 2)")
    p.add_argument("--rtl-alt", type=float, default=None,
                   help="RTL altitude above home, m (default 5 m over the tallest building, at least 15 m)")
    p.add_argument("--fence-margin", type=float, default=0.0, help="geofence margin around the grid, m (default 0)")
    p.add_argument("--signing-key", default=None, metavar="FILE", help="MAVLink 2 signing key (32 bytes or 64 hex)")
    p.add_argument("--new-key", default=None, metavar="FILE", help="write a new random signing key there and use it")
    p.add_argument("--video-port", type=int, default=5800, help="MJPEG HTTP port (default 5800; 0: a free one)")
    p.add_argument("--video-bind", default="127.0.0.1", help="MJPEG server interface (default 127.0.0.1)")
    p.add_argument("--video-fps", type=float, default=5.0, help="camera frames per second while watched (default 5)")
    p.add_argument("--no-video", action="store_true", help="no camera stream")
    p.add_argument("--resolution", default=None, help="camera frame size WxH (default params.toml, 416x416)")
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id (default 1)")
    p.add_argument("--control-hz", type=int, default=None, help="flight controller rate (default 240)")
    p.add_argument("--renderer", default=None, help="auto | tiny | egl")
    p.add_argument("--duration", type=float, default=None, help="stop after this many wall seconds")
    p.add_argument("--status-every", type=float, default=10.0, help="a status line every N s (0: none)")
    p.add_argument("--quiet", action="store_true", help="no status lines")
    p.add_argument("--seed", type=int, default=0, help="seed of the default world")
    options.world_dirs(p)
    options.threads(p)
    p.set_defaults(func=cmd_sitl)
