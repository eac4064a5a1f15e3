"""``scmp-sim bench sim``: simulator speed over a city scene.

- Real-time factor (simulated seconds per wall second, no rendering) of the M100 flying a
  straight 100 m leg at cruise speed over the scene, 45 m up: the compiled loop (the default),
  the compiled loop with a contact query every 4 steps everywhere (worst case), the
  PyBullet-integrating reference loop at 240 Hz and at 60 Hz control, and PyBullet stepping
  alone (forces held, no controller) as the baseline of the same run.
- Camera frame time at 416x416 and 640x480 for TinyRenderer and EGL (where the plugin loads),
  from 60 m up looking straight down over the grid centre, median of ``--frames``.

It flies straight legs, not a mission, so it builds its vehicle with
:func:`scmp_sim.sim.vehicle.sim_vehicle_for` rather than through :mod:`scmp_sim.assembly`.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from scmp_sim.bench.report import bench_world, emit_section, log, section_head
from scmp_sim.errors import UserError

SECTION = "sim"
TITLE = "Simulator"
DESCRIPTION = __doc__.splitlines()[0]
#: A real-time factor the compiled loop must reach (simulated s per wall s).
GOAL_RTF = 500.0


def _leg_rt(sc, seconds: float, cache_dir, repeats: int, **kw) -> dict:
    """Median real-time factor of ``repeats`` straight 100 m x 100 m legs 45 m up, each
    ``seconds`` simulated seconds long (``kw`` go to sim_vehicle_for; ``check_everywhere``:
    a contact query every 4 steps everywhere)."""
    # pybullet, the simulator: heavy; `scmp-sim` imports this module to build its parser, so it loads when the bench runs
    from scmp_sim.sim.clearance import ClearanceMap
    from scmp_sim.sim.vehicle import sim_vehicle_for

    worst = kw.pop("check_everywhere", False)
    rts, near, crashed, dist = [], 0.0, False, 0.0
    v = sim_vehicle_for(sc, cache_dir=cache_dir, **kw)
    try:
        if worst:   # every free-flight batch counts as near a building: contact checks every 4 steps
            v._clearance = ClearanceMap(np.full((1, 1), np.inf), -1e8, -1e8, 1e9, 0.0)
        v.arm()
        v.takeoff(45.0)
        for _ in range(repeats):
            start = v.state().position.copy()
            v.controller.set_position_target(start + np.array([100.0, 100.0, 0.0]), sc.cruise_speed)
            n = int(round(seconds / v.dt))
            k0, c0 = v.kernel_steps, v.kernel_checked_steps
            t0 = time.perf_counter()
            v.step(n)
            rts.append(n * v.dt / (time.perf_counter() - t0))
            near = (v.kernel_checked_steps - c0) / max(v.kernel_steps - k0, 1)
            crashed |= v.crashed
            dist = float(np.linalg.norm(v.state().position - start))
            v.controller.set_position_target(start, sc.cruise_speed)   # fly back (not timed)
            v.step(n)
    finally:
        v.close()
    return {"rt": statistics.median(rts), "runs": rts, "crashed": crashed, "distance": dist, "near": near}


def realtime_factors(sc, seconds: float, cache_dir, repeats: int = 3) -> dict:
    """Real-time factor per loop (label -> rt, runs, crashed, distance m, near share)."""
    # pybullet, the simulator: heavy; `scmp-sim` imports this module to build its parser, so it loads when the bench runs
    import pybullet as p
    from scmp_sim.sim.vehicle import sim_vehicle_for

    out = {
        "compiled loop (default), controller at 240 Hz": _leg_rt(sc, seconds, cache_dir, repeats),
        "compiled loop, PyBullet contact check every 4 steps everywhere (worst case)":
            _leg_rt(sc, seconds, cache_dir, repeats, check_everywhere=True),
        "PyBullet integrating, controller at 240 Hz": _leg_rt(sc, seconds / 4, cache_dir, 1, integrator="bullet"),
        "PyBullet integrating, controller at 60 Hz (4 substeps)":
            _leg_rt(sc, seconds / 4, cache_dir, 1, integrator="bullet", control_hz=60),
    }
    # PyBullet alone on the same scene and body: constant hover forces, no Python control
    v = sim_vehicle_for(sc, cache_dir=cache_dir, integrator="bullet")
    try:
        v.arm()
        v.takeoff(45.0)
        w = v.rotors.w.copy()
        thrust = float(v.airframe.rotor.thrust_coefficient * (w ** 2).sum())
        rts = []
        pose = p.getBasePositionAndOrientation(v.body, physicsClientId=v.client)
        for _ in range(repeats):
            # from the same hover pose each time (held forces drift; a body that wanders into the
            # city would be timed on its contacts)
            p.resetBasePositionAndOrientation(v.body, *pose, physicsClientId=v.client)
            p.resetBaseVelocity(v.body, [0, 0, 0], [0, 0, 0], physicsClientId=v.client)
            m = int(round(seconds / v.dt))
            t0 = time.perf_counter()
            for _ in range(m):
                p.applyExternalForce(v.body, -1, [0, 0, thrust], [0, 0, 0], p.LINK_FRAME, physicsClientId=v.client)
                p.stepSimulation(physicsClientId=v.client)
            rts.append(m * v.dt / (time.perf_counter() - t0))
        out["PyBullet stepping alone (240 Hz, forces held, no controller)"] = {
            "rt": statistics.median(rts), "runs": rts, "crashed": False, "distance": float("nan"), "near": None}
    finally:
        v.close()
    return out


def frame_times(sc, frames: int, cache_dir) -> dict:
    """Median seconds per ``Renderer.render`` by renderer ('tiny', 'egl') and resolution
    ('416x416', '640x480'), or {'note': why} for a renderer that does not load."""
    # pybullet, the simulator: heavy; `scmp-sim` imports this module to build its parser, so it loads when the bench runs
    import pybullet as p
    from scmp_sim.sim.airframe import load_airframe
    from scmp_sim.sim.camera import Renderer, camera_intrinsics
    from scmp_sim.sim.render_backend import egl_status
    from scmp_sim.sim.scene import CityScene
    from scmp_sim.world.mesh import build_meshes

    a = load_airframe()
    ms = build_meshes(sc.city, cache_dir)
    c = p.connect(p.DIRECT)
    scene = CityScene(sc.city, ms, c)
    e0, n0, e1, n1 = sc.grid.spec.extent
    pos = np.array([(e0 + e1) / 2, (n0 + n1) / 2, 60.0])
    # optical frame -> ENU, columns x (image right) = east, y (image down) = south, z (forward) = down
    rot = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    out = {}
    egl_ok, egl_why = egl_status()
    try:
        for kind in ("tiny", "egl"):
            if kind == "egl" and not egl_ok:
                out[kind] = {"note": f"EGL not available: {egl_why}"}
                continue
            r = Renderer(kind)
            for res in ((416, 416), (640, 480)):
                k = camera_intrinsics(a, res)
                r.render(scene, pos, rot, k)  # warm-up (first frames load textures / print banners)
                ts = []
                for _ in range(frames):
                    t0 = time.perf_counter()
                    r.render(scene, pos, rot, k)
                    ts.append(time.perf_counter() - t0)
                out.setdefault(kind, {})[f"{res[0]}x{res[1]}"] = statistics.median(ts)
    finally:
        scene.close()
        p.disconnect(c)
    return out


def look_frame_times(sc, frames: int, cache_dir) -> dict:
    """Median seconds per TinyRenderer ``Renderer.render`` at 416 x 416 for the 'plain' look (the
    scene before issue 16) and the 'city' look, measured in one process, interleaved per frame:
    (a) ``frames`` random views as the data generator draws them (30-120 m up, pitch -90..-30,
    any heading, HFOV 70-92 deg; seeded), (b) a flight leg: nadir frames 10 m apart (one per
    planning step of a 10 m grid) 45 m up across the grid. Also each look's scene build (the
    first render client: for the city look its roof specs, ground cover (from the mesh cache's
    ground folder when there), height raster and render files, written into an empty folder)."""
    # pybullet, numba and trimesh (the scenes, the renderer): heavy; `scmp-sim` imports this module for its parser
    import pybullet as p
    from scmp_sim.datagen.poses import camera_pose
    from scmp_sim.sim.camera import Renderer
    from scmp_sim.sim.scene import CityScene
    from scmp_sim.world.mesh import build_meshes

    ms = build_meshes(sc.city, cache_dir)
    rng = np.random.default_rng(20261217)
    e0, n0, e1, n1 = sc.grid.spec.extent
    rand = []
    for _ in range(frames):
        alt = rng.uniform(30, 120)
        rand.append(camera_pose((rng.uniform(e0, e1), rng.uniform(n0, n1), alt), rng.uniform(-90, -30),
                                rng.uniform(0, 360), 416, rng.uniform(70, 92), alt, None))
    leg = [camera_pose((e0 + 0.2 * (e1 - e0) + 10.0 * i, (n0 + n1) / 2, 45.0), -90.0, 90.0, 416, 76.7, 45.0, None)
           for i in range(frames)]
    out: dict = {}
    scenes = {}
    clients = []
    try:
        with tempfile.TemporaryDirectory(prefix="scmp-bench-look-") as tmp:
            for look in ("plain", "city"):
                c = p.connect(p.DIRECT)
                clients.append(c)
                t0 = time.perf_counter()
                sc_ = CityScene(sc.city, ms, c, look=look, render_dir=Path(tmp) / look)
                r = Renderer("tiny")
                r.render(sc_, rand[0].position, rand[0].rotation, rand[0].intrinsics)   # loads, numba warm
                out[look] = {"build_s": time.perf_counter() - t0, "random": [], "leg": []}
                scenes[look] = (sc_, r)
            for name, poses in (("random", rand), ("leg", leg)):
                for ps in poses:
                    for look, (sc_, r) in scenes.items():
                        t0 = time.perf_counter()
                        r.render(sc_, ps.position, ps.rotation, ps.intrinsics)
                        out[look][name].append(time.perf_counter() - t0)
            for sc_, _ in scenes.values():
                sc_.close()
    finally:
        for c in clients:
            p.disconnect(c)
    for look in out:
        for name in ("random", "leg"):
            out[look][name] = statistics.median(out[look][name])
    return out


def run(args) -> int:
    """``scmp-sim bench sim``: options world, data_dir, cache_dir, seconds, frames, out."""
    if args.frames < 1 or args.seconds <= 0:
        raise UserError("--frames must be >= 1 and --seconds > 0")
    sc, note = bench_world(args.world, args.data_dir)
    log(f"bench sim on {sc.name}{note}: real-time factors over {args.seconds:g} s of flight ...")
    rts = realtime_factors(sc, args.seconds, args.cache_dir)
    log("frame times ...")
    fts = frame_times(sc, args.frames, args.cache_dir)
    log("scene looks ...")
    lts = look_frame_times(sc, max(args.frames, 20), args.cache_dir)
    lines = section_head(SECTION, TITLE, "scmp-sim bench sim", "scmp_sim/bench/sim.py") + [
             f"- scene: `{sc.name}`{note}, {len(sc.city.modelled())} buildings as merged static meshes; the M100 "
             f"flies a straight leg at {sc.cruise_speed:g} m/s, 45 m up, for {args.seconds:g} simulated seconds; "
             "no rendering during the run", "",
             "| loop | real-time factor (median) | runs | goal |", "|---|---|---|---|"]
    base = rts["PyBullet stepping alone (240 Hz, forces held, no controller)"]["rt"]
    for label, r in rts.items():
        goal = "" if label.startswith("PyBullet stepping") else (
            f">= {GOAL_RTF:g}x: " + ("PASS" if r["rt"] >= GOAL_RTF else "MISS"))
        runs = ", ".join(f"{x:,.0f}" for x in r["runs"])
        lines.append(f"| {label} | {r['rt']:,.0f}x ({r['rt'] / base:.2f} of PyBullet alone) | {runs} | {goal} |")
    near = rts["compiled loop (default), controller at 240 Hz"]["near"]
    lines += ["", "The compiled loop (scmp_sim/sim/fastloop.py, numba) runs the controller, rotor lag, forces and "
              "the rigid body in one call per batch; PyBullet keeps the scene, the contacts near buildings and "
              "the ground, and everything after a crash. Clear of every building (the clearance map, "
              "scmp_sim/sim/clearance.py) it skips PyBullet's contact query; within the map's margin it asks "
              f"PyBullet after every 4 steps (share of this leg's steps near a building: {100 * (near or 0):.0f}%; "
              "the worst-case row asks everywhere). The PyBullet-integrating rows are the reference loop "
              "(`integrator='bullet'`), bound by Python per step; tests/test_fastloop.py checks both fly the same "
              "leg within 5 cm.", "",
              f"Camera frame time (median of {args.frames}, 60 m up, straight down over the grid centre; "
              "whole `Renderer.render`: image, depth, segmentation mapped to buildings):", "",
              "| renderer | 416x416 | 640x480 |", "|---|---|---|"]
    for kind, r in fts.items():
        if "note" in r:
            lines.append(f"| {kind} | {r['note']} | |")
        else:
            lines.append(f"| {kind} | {1000 * r['416x416']:.0f} ms | {1000 * r['640x480']:.0f} ms |")
    lines += ["", "On this machine EGL runs on Mesa llvmpipe (software), so it is not faster than TinyRenderer; "
              "`Renderer('auto')` picks EGL only on a hardware GPU.", "",
              f"Scene looks (TinyRenderer, 416x416, median of {max(args.frames, 20)} frames each, the two looks "
              "interleaved frame by frame in one process): 'plain' is the scene before issue 16 (class-coloured "
              "boxes, one-colour ground), 'city' the default (roofs by type, one colour distribution, ground "
              "cover, trees, shadows; scmp_sim/sim/look/city_look.py). Random views as the data generator draws them "
              "(30-120 m, pitch -90..-30 deg); a flight leg of nadir frames 10 m apart, 45 m up.", "",
              "| look | random views | flight leg | scene build (first render client) |", "|---|---|---|---|"]
    for look, r in lts.items():
        lines.append(f"| {look} | {1000 * r['random']:.0f} ms | {1000 * r['leg']:.0f} ms | {r['build_s']:.1f} s |")
    ratio_r = lts["city"]["random"] / lts["plain"]["random"]
    ratio_l = lts["city"]["leg"] / lts["plain"]["leg"]
    lines += ["", f"City / plain: {ratio_r:.2f}x on random views, {ratio_l:.2f}x on the flight leg "
              f"(goal <= 1.5x: {'PASS' if max(ratio_r, ratio_l) <= 1.5 else 'MISS'})."]
    emit_section(args.out, SECTION, TITLE, lines)
    return 0
