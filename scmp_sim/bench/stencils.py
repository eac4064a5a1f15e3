"""``scmp-sim bench stencils``: the camera risk model's build times, the planner on its stencils, and the ray test.

Measured on one world (default portland-gateway-100; --world), in one process:

(a) stencils: ``scmp_sim.world.exposure.camera_stencils`` for every region and every planner mode
    (nominal, reduced, privacy), cold (``use_cache=False``: private areas, height map, the numba
    kernel, the class defaults) with the kernel already compiled, median of ``--cold`` builds;
    from the cache (an entry written by the cold scenario load below), median of ``--loads``
    loads; the numba kernel's compile on its own, in a fresh child process with an empty
    ``NUMBA_CACHE_DIR`` (first call minus second call on a one-region problem), and the first call
    in this process (numba's on-disk cache loaded, or a compile where it is stale);
(b) the private areas alone (``scmp_sim.world.private_areas.private_areas``), and the world's
    scenario load (``load_scenario``) under each risk model: sphere, camera with an empty
    stencil cache (the build included) and camera from the cache;
(c) the planner on the camera model's stencils beside the sphere model on the same world: the
    median SC-MP step (``planner.episode.run_episode``, every ``SCMP.step`` of one grid episode
    from the world's own prior and view radius) and the exact (8) solve of the full mission
    with camera (every region known, cost field built before timing, as ``bench planner``);
(d) the occlusion test the model makes, on the same (ground point, camera cell) pairs drawn
    from the world (points of the private areas of ``--ray-regions`` regions, camera cells in
    their candidate boxes, kept where some mode has the point in its frame at >= the detect
    density): the numba march on the 0.5 m height map (``exposure._visible``, all threads and
    one) against Embree ray casts on the city's merged meshes (``mesh.class_meshes``) through
    trimesh's ``RayMeshIntersector`` and through embreex directly; rays/s, the scene's build
    time and how often the two answers agree. embreex is optional (``pip install embreex``);
    without it that row says so.

Times are wall seconds (``time.perf_counter``). The stencil cache is a fresh temporary folder
unless ``--cache-dir`` names one (the user's cache is left alone).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.episode import run_episode
from planner.exact import Plan
from planner.online import SCMP

from scmp_sim.bench.planner import _Timed, time_exact
from scmp_sim.bench.report import (DEFAULT_WORLD, bench_world, emit_section, format_load, load_average, log,
                                   section_head)
from scmp_sim.errors import UserError
from scmp_sim.resources import CACHE_DIR_ENV, REPO_ROOT
from scmp_sim.world.city import City
from scmp_sim.world.private_areas import PrivateAreas, private_areas
from scmp_sim.world.scenario import camera_model_config, camera_risk_of, load_scenario

SECTION = "stencils"
TITLE = "Camera risk model: stencils, planner, ray test"
DESCRIPTION = __doc__.split("\n\n")[0].split(": ", 1)[1]

GOAL_COLD_S = 60.0          # stencils of portland-gateway-100, cold, 2 cores
GOAL_CACHE_S = 1.0          # ... from the cache
GOAL_STEP_S = 0.010         # SC-MP step median, camera stencils, 100x100x10
GOAL_EXACT_S = 0.2          # exact (8), camera stencils, 100x100x10
GOAL_WORLD = DEFAULT_WORLD  # the goals are stated for this world
GOAL_CORES = 2


@dataclass(frozen=True)
class Preset:
    """Settings an option left out takes: cold (cold builds), loads (cache loads), scenario
    (scenario loads per model), pairs (ray pairs), regions (regions they come from), compile
    (measure the numba compile in a child)."""

    cold: int
    loads: int
    scenario: int
    pairs: int
    regions: int
    compile: bool


FULL = Preset(cold=3, loads=5, scenario=3, pairs=1_000_000, regions=300, compile=True)
QUICK = Preset(cold=1, loads=2, scenario=1, pairs=20_000, regions=20, compile=False)


# ----------------------------------------------------------------------------- helpers

def _med(xs) -> float:
    return statistics.median(xs) if xs else math.nan


def _fmt_s(x: float) -> str:
    if not math.isfinite(x):
        return "n/a"
    if x < 1e-3:
        return f"{x * 1e6:.0f} us"
    if x < 1.0:
        return f"{x * 1e3:.1f} ms"
    return f"{x:.2f} s"


def _fmt_rate(x: float) -> str:
    """A count (or a count per second) in M or k."""
    return f"{x / 1e6:.2f} M" if x >= 1e6 else f"{x / 1e3:.0f} k"


@contextmanager
def _cache_env(path: Path):
    """``$SCMP_CACHE_DIR`` = path while the scenario loads run (they take the cache from it)."""
    old = os.environ.get(CACHE_DIR_ENV)
    os.environ[CACHE_DIR_ENV] = str(path)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(CACHE_DIR_ENV, None)
        else:
            os.environ[CACHE_DIR_ENV] = old


def _h_of_class(world) -> np.ndarray:
    return np.array([rc.h for rc in world.risk_classes], dtype=np.float64)


def _one_region(sc, areas):
    """A one-region problem of the world (the first region with an area): for a kernel call."""
    w = sc.mission.world
    r = next((i for i, a in enumerate(areas.area_m2) if a > 0), 0)
    pa = PrivateAreas((areas.polygons[r],), areas.building[r:r + 1], areas.yard_m)
    return w.region_centres[r:r + 1], w.region_classes[r:r + 1], pa


def _kernel_call(sc, areas, model) -> float:
    """Seconds of one compute_stencils call on a one-region problem."""
    from scmp_sim.world.exposure import compute_stencils  # numba: heavy

    centres, classes, pa = _one_region(sc, areas)
    t0 = time.perf_counter()
    compute_stencils(sc.grid, centres, classes, _h_of_class(sc.mission.world), pa, model)
    return time.perf_counter() - t0


# ----------------------------------------------------------------------------- (a), (b)

def compile_in_child(world_source: str, data_dir: str | None) -> dict | None:
    """The numba kernel's compile: a fresh process with an empty NUMBA_CACHE_DIR times its first
    and second compute_stencils call on a one-region problem of the world; None if it failed."""
    with tempfile.TemporaryDirectory(prefix="scmp-numba-") as d:
        env = {**os.environ, "NUMBA_CACHE_DIR": d, "PYTHONPATH": str(REPO_ROOT)}
        cmd = [sys.executable, "-m", "scmp_sim.bench.stencils", "--child-compile", world_source]
        if data_dir:
            cmd += ["--data-dir", str(data_dir)]
        r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO_ROOT, timeout=600)
    if r.returncode != 0:
        log(f"  compile child failed: {r.stderr.strip().splitlines()[-1:] or r.returncode}")
        return None
    return json.loads(r.stdout.strip().splitlines()[-1])


def _child_compile(world: str, data_dir: str | None) -> int:
    sc = load_scenario(world, data_dir)
    model = _camera_model()
    areas = private_areas(sc.grid, model.privacy.yard_m)
    first = _kernel_call(sc, areas, model)
    second = _kernel_call(sc, areas, model)
    print(json.dumps({"first": first, "second": second}))
    return 0


def _camera_model():
    """The camera model with the planner modes the camera model plans with (nominal, reduced,
    privacy) and params.toml's privacy constants: for the kernel's warm-up and compile calls
    (numba compiles per argument types, so any world's model will do; the figures of (a) use
    the scenario's own)."""
    return camera_risk_of(camera_model_config(), {})


def bench_build(sc_sphere, preset: Preset, cache: Path, data_dir, log=log) -> dict:
    """(a) and (b); returns the figures and the camera-model scenario (for (c), (d))."""
    from scmp_sim.world.exposure import camera_stencils  # numba: heavy

    src = sc_sphere.source
    res: dict = {}
    # scenario, sphere
    t = []
    for _ in range(preset.scenario):
        t0 = time.perf_counter()
        load_scenario(src, data_dir, risk_model="sphere")
        t.append(time.perf_counter() - t0)
    res["load_sphere"] = t
    # private areas alone
    yard = (sc_sphere.camera_risk.privacy.yard_m if sc_sphere.camera_risk is not None else 10.0)
    t, areas = [], None
    for _ in range(max(1, preset.scenario)):
        t0 = time.perf_counter()
        areas = private_areas(sc_sphere.grid, yard)
        t.append(time.perf_counter() - t0)
    res["areas"] = t
    res["n_areas"] = int(sum(1 for a in areas.area_m2 if a > 0))
    res["area_m2"] = float(np.sum(areas.area_m2))
    # the kernel's first call in this process (numba's on-disk cache, or a compile)
    model0 = _camera_model()
    res["first_call"] = _kernel_call(sc_sphere, areas, model0)
    res["second_call"] = _kernel_call(sc_sphere, areas, model0)
    log(f"  private areas {_fmt_s(_med(res['areas']))}, kernel first call {_fmt_s(res['first_call'])}")
    # scenario, camera: empty stencil cache (build + write), then from the cache
    with _cache_env(cache):
        t0 = time.perf_counter()
        csc = load_scenario(src, data_dir, risk_model="camera")
        res["load_camera_cold"] = time.perf_counter() - t0
        if csc.camera_build.from_cache:
            raise UserError(f"the stencil cache {cache} already holds this world: give an empty --cache-dir")
        log(f"  scenario load, camera model, empty cache: {_fmt_s(res['load_camera_cold'])}")
        t = []
        for _ in range(preset.scenario):
            t0 = time.perf_counter()
            again = load_scenario(src, data_dir, risk_model="camera")
            t.append(time.perf_counter() - t0)
            if not again.camera_build.from_cache:
                raise UserError("stencil cache did not behave: a second camera-model load missed it")
        res["load_camera_cached"] = t
    w = csc.mission.world
    h = _h_of_class(w)
    model = csc.camera_risk
    res["modes"] = model.mode_names
    res["regions"] = w.n_regions
    # cold builds (kernel compiled)
    t, build = [], None
    for i in range(preset.cold):
        build = camera_stencils(csc.grid, w.region_centres, w.region_classes, h, model, use_cache=False)
        t.append(build.seconds)
        log(f"  cold build {i + 1}/{preset.cold}: {_fmt_s(build.seconds)}")
    res["cold"] = t
    # where a cold build's time goes: the model's kernel (compute_stencils) with the city's
    # buildings as occluders, and with none (an empty city: every ray test returns at once)
    from scmp_sim.world.exposure import compute_stencils  # numba: heavy

    t0 = time.perf_counter()
    compute_stencils(csc.grid, w.region_centres, w.region_classes, h, build.areas, model)
    res["kernel"] = time.perf_counter() - t0
    empty = City("empty", csc.grid.city.frame, ())
    t0 = time.perf_counter()
    compute_stencils(csc.grid, w.region_centres, w.region_classes, h, build.areas, model, city=empty)
    res["kernel_open"] = time.perf_counter() - t0
    log(f"  compute_stencils {_fmt_s(res['kernel'])}, without occluders {_fmt_s(res['kernel_open'])}")
    res["entries"] = int(build.stencils.values.size)
    res["stencil_cells"] = int(build.stencils.offsets.shape[0])
    # from the cache (the entry the cold scenario load wrote)
    t = []
    for _ in range(preset.loads):
        b = camera_stencils(csc.grid, w.region_centres, w.region_classes, h, model, cache=cache / "stencils")
        if not b.from_cache:
            raise UserError("stencil cache did not behave: camera_stencils missed the entry the scenario wrote")
        t.append(b.seconds)
    res["cached"] = t
    same = (np.array_equal(b.stencils.offsets, build.stencils.offsets)
            and np.allclose(b.stencils.values, build.stencils.values, equal_nan=True))
    res["cache_equal"] = bool(same)
    entry = next(iter(sorted((cache / "stencils").glob("*.npz"))), None)
    res["entry_mb"] = entry.stat().st_size / 1e6 if entry else math.nan
    log(f"  from the cache: {_fmt_s(_med(t))}")
    return res, csc


# ----------------------------------------------------------------------------- (c)

def bench_planner_on(sc) -> dict:
    """Median SC-MP step over one grid episode and the exact (8) solve on ``sc``'s mission."""
    mission = sc.mission
    time_exact(mission)  # warm-up: allocator, caches
    ex, plan = [], None
    for _ in range(3):
        te, plan = time_exact(mission)
        ex.append(te)
    p = _Timed(SCMP())
    r = run_episode(mission, p, sc.prior, sc.view_radius)
    return dict(step=p.times, status=r.status, exact=ex, feasible=isinstance(plan, Plan),
                objective=plan.objective if isinstance(plan, Plan) else math.nan)


# ----------------------------------------------------------------------------- (d)

_march_all = None


def _march():
    """The numba wrapper over exposure._visible (compiled on first use; numba is heavy)."""
    global _march_all
    if _march_all is None:
        # numba (and world.exposure, its kernels): heavy, compiled on first use
        import numba

        from scmp_sim.world.exposure import _visible

        @numba.njit(parallel=True, cache=True)
        def march_all(px, py, cx, cy, cz, hm, hx0, hy0, hres, hmax, out):
            for i in numba.prange(len(px)):
                out[i] = _visible(px[i], py[i], cx[i], cy[i], cz[i], hm, hx0, hy0, hres, hmax)

        _march_all = march_all
    return _march_all


def ray_pairs(sc, n_pairs: int, n_regions: int, seed: int = 0) -> np.ndarray:
    """(n, 5) float64 pairs (px, py, cx, cy, cz): a ground point of a region's private area (the
    model's lattice) and a free camera cell centre in that region's candidate box, kept where
    some planner mode has the point in its recorded frame at >= the detect density (the tests
    the kernel makes). ``n_regions`` regions, spread evenly over the ones with an area."""
    # numba (world.exposure's kernels): heavy; `scmp-sim` imports this module for its parser
    from scmp_sim.world.exposure import candidate_cells, layer_boxes, mode_arrays, reach_of, sample_area

    model = sc.camera_risk
    areas = sc.private_areas()
    g = sc.grid
    cs = g.spec.cell_size
    e0, n0 = g.spec.origin
    X, Y, Z = g.shape
    axes, tans, focal = mode_arrays(model.modes)
    thr0 = float(model.privacy.px_per_m[0])
    reach = reach_of(layer_boxes(g, axes, tans, focal, thr0))   # the kernel's candidate boxes
    if reach is None:
        return np.zeros((0, 5))
    cand = [i for i, a in enumerate(areas.area_m2) if a > 0]
    if not cand:
        return np.zeros((0, 5))
    pick = np.unique(np.linspace(0, len(cand) - 1, min(n_regions, len(cand))).round().astype(int))
    regions = [cand[i] for i in pick]
    per = int(math.ceil(n_pairs / len(regions)))
    rng = np.random.default_rng(seed)
    out = []
    free = ~g.obstacles
    for r in regions:
        pts = sample_area(areas.polygons[r])
        i0, j0, i1, j1 = candidate_cells(g, reach, (*pts.min(axis=0), *pts.max(axis=0)))
        cells = np.argwhere(free[i0:i1 + 1, j0:j1 + 1, :]) + np.array([i0, j0, 0])
        if not len(cells):
            continue
        got, tries = [], 0
        while sum(len(x) for x in got) < per and tries < 20:
            tries += 1
            q = rng.integers(0, len(pts), 4 * per)
            c = cells[rng.integers(0, len(cells), 4 * per)]
            cc = np.stack([e0 + (c[:, 0] + 0.5) * cs, n0 + (c[:, 1] + 0.5) * cs, (c[:, 2] + 0.5) * cs], axis=1)
            d = np.concatenate([pts[q], np.zeros((len(q), 1))], axis=1) - cc
            ok = np.zeros(len(q), dtype=bool)
            for m in range(len(focal)):
                z = d @ axes[m, 0]
                x = d @ axes[m, 1]
                y = d @ axes[m, 2]
                ok |= (z > 0.1) & (np.abs(x) <= z * tans[m, 0]) & (np.abs(y) <= z * tans[m, 1]) & \
                    (focal[m] / np.maximum(z, 1e-9) >= thr0)
            got.append(np.concatenate([pts[q][ok], cc[ok]], axis=1))
        if got:
            out.append(np.concatenate(got)[:per])
    pairs = np.concatenate(out) if out else np.zeros((0, 5))
    return pairs[:n_pairs]


def bench_rays(sc, n_pairs: int, n_regions: int) -> dict:
    """(d): the same pairs through the height-map march and through Embree."""
    # numba (and world.exposure, its kernels): heavy, only when the ray test runs
    import numba

    from scmp_sim.world.exposure import height_map

    res: dict = {}
    t0 = time.perf_counter()
    pairs = ray_pairs(sc, n_pairs, n_regions)
    res["pairs_s"] = time.perf_counter() - t0
    res["pairs"] = len(pairs)
    res["regions"] = n_regions
    if not len(pairs):
        return res
    g = sc.grid
    e0, n0 = g.spec.origin
    X, Y, _ = g.shape
    cs = g.spec.cell_size
    t0 = time.perf_counter()
    hm, hx0, hy0, hres = height_map(g.city, (e0 - 200.0, n0 - 200.0, e0 + X * cs + 200.0, n0 + Y * cs + 200.0))
    res["hm_s"] = time.perf_counter() - t0
    res["hm_shape"] = hm.shape
    hmax = float(hm.max()) if hm.size else 0.0
    px, py, cx, cy, cz = (np.ascontiguousarray(pairs[:, k]) for k in range(5))
    march = _march()
    vis = np.zeros(len(pairs), dtype=np.bool_)
    t0 = time.perf_counter()
    march(px[:8], py[:8], cx[:8], cy[:8], cz[:8], hm, hx0, hy0, hres, hmax, vis[:8])
    res["march_first_s"] = time.perf_counter() - t0
    threads = numba.get_num_threads()
    res["threads"] = threads
    for label, nt in (("march", threads), ("march_1", 1)):
        numba.set_num_threads(nt)
        ts = []
        for _ in range(3):
            t0 = time.perf_counter()
            march(px, py, cx, cy, cz, hm, hx0, hy0, hres, hmax, vis)
            ts.append(time.perf_counter() - t0)
        res[label] = _med(ts)
    numba.set_num_threads(threads)
    res["visible_hm"] = float(vis.mean())
    res.update(_embree(sc, pairs, vis))
    return res


def _embree(sc, pairs: np.ndarray, vis_hm: np.ndarray) -> dict:
    """Embree on the merged class meshes: trimesh's RayMeshIntersector (first hit per ray, its
    distance against the segment's) and embreex's scene directly (the DISTANCE query)."""
    try:
        import embreex  # noqa: F401  (optional: pip install embreex; measured only)
        from trimesh.ray.ray_pyembree import RayMeshIntersector  # trimesh: heavy
    except ImportError:
        return {"embree": None}
    # trimesh (meshes): heavy; imported where used
    import trimesh

    from scmp_sim.world.mesh import class_meshes

    out: dict = {"embree": True}
    t0 = time.perf_counter()
    meshes = class_meshes(sc.grid.city)
    merged = trimesh.util.concatenate(list(meshes.values()))
    out["mesh_s"] = time.perf_counter() - t0
    out["faces"] = len(merged.faces)
    eps = 1e-3
    o = np.stack([pairs[:, 0], pairs[:, 1], np.full(len(pairs), eps)], axis=1)
    seg = pairs[:, 2:5] - o
    length = np.linalg.norm(seg, axis=1)
    d = seg / length[:, None]
    # the scene: Embree builds its BVH on the first query; one ray included
    t0 = time.perf_counter()
    inter = RayMeshIntersector(merged)
    inter.intersects_first(o[:1], d[:1])
    out["scene_s"] = time.perf_counter() - t0
    # trimesh's public API: first hit location per ray
    t0 = time.perf_counter()
    loc, idx_ray, _ = inter.intersects_location(o, d, multiple_hits=False)
    out["trimesh_s"] = time.perf_counter() - t0
    hit_t = np.full(len(pairs), np.inf)
    hit_t[idx_ray] = np.linalg.norm(loc - o[idx_ray], axis=1)
    vis_tm = hit_t >= length - eps
    # embreex directly: the distance to the first hit (scene coordinates are scaled by trimesh)
    wrap = inter._scene
    t0 = time.perf_counter()
    dist = wrap.run(o, d.astype(np.float32), query="DISTANCE")
    out["embreex_s"] = time.perf_counter() - t0
    vis_em = np.asarray(dist, dtype=np.float64) / wrap.scale >= length - eps
    out["visible_mesh"] = float(vis_em.mean())
    out["agree"] = float(np.mean(vis_em == vis_hm))
    out["hm_only"] = float(np.mean(vis_hm & ~vis_em))     # height map: clear; mesh: a hit
    out["mesh_only"] = float(np.mean(~vis_hm & vis_em))
    out["tm_em_agree"] = float(np.mean(vis_tm == vis_em))
    return out


# ----------------------------------------------------------------------------- report

def goals(res: dict) -> list[tuple[str, str, str]]:
    on = res["world"] == GOAL_WORLD

    def verdict(x, goal):
        if not on:
            return f"n/a (world {res['world']})"
        return "PASS" if x <= goal else "MISS"

    b, cam = res["build"], res["planner"]["camera"]
    rows = [(f"stencils of {GOAL_WORLD}, cold, <= {GOAL_COLD_S:g} s on {GOAL_CORES} cores",
             _fmt_s(_med(b["cold"])), verdict(_med(b["cold"]), GOAL_COLD_S)),
            (f"stencils from the cache <= {GOAL_CACHE_S:g} s", _fmt_s(_med(b["cached"])),
             verdict(_med(b["cached"]), GOAL_CACHE_S)),
            (f"SC-MP step median, camera stencils, 100x100x10 <= {GOAL_STEP_S * 1e3:g} ms",
             _fmt_s(_med(cam["step"])), verdict(_med(cam["step"]), GOAL_STEP_S)),
            (f"exact (8), camera stencils, 100x100x10 <= {GOAL_EXACT_S:g} s", _fmt_s(_med(cam["exact"])),
             verdict(_med(cam["exact"]), GOAL_EXACT_S))]
    return rows


def markdown_lines(res: dict) -> list[str]:
    b, pl, rays, s = res["build"], res["planner"], res["rays"], res["settings"]
    import numba  # numba: heavy, for its version only

    lines = section_head(SECTION, TITLE, "scmp-sim bench stencils", "scmp_sim/bench/stencils.py",
                         extra=f"numba {numba.__version__}, {res['threads']} numba threads") + [
        f"- world: `{res['world']}`{res['note']}, grid {res['shape']}, {b['regions']} regions "
        f"({b['n_areas']} with a private area, {b['area_m2'] / 1e4:.1f} ha in all), planner modes "
        f"{', '.join(b['modes'])}; stencils: {b['stencil_cells']:,} (region, cell) entries x "
        f"{len(b['modes'])} modes; cache entry {b['entry_mb']:.1f} MB",
        f"- whole bench {res['total_s']:.0f} s; load average (1/5/15 min) {format_load(res['load'][0])} at the "
        f"start, {format_load(res['load'][1])} at the end (other work on the machine skews the figures)",
        "",
        "### Stencils and scenario loads",
        "",
        "| what | time | runs |",
        "|---|---|---|",
        f"| stencils, cold (`camera_stencils(..., use_cache=False)`, kernel compiled) | "
        f"**{_fmt_s(_med(b['cold']))}** | median of {len(b['cold'])}: "
        f"{', '.join(_fmt_s(x) for x in b['cold'])} (fastest {_fmt_s(min(b['cold']))}) |",
        f"| stencils from the cache | **{_fmt_s(_med(b['cached']))}** | median of {len(b['cached'])} |",
        f"| private areas alone (`private_areas`) | {_fmt_s(_med(b['areas']))} | median of {len(b['areas'])} |",
    ]
    occl = b["kernel"] - b["kernel_open"]
    lines += [
        f"| of which `compute_stencils` (lattice, height map, numba kernel, sparse stencils; the rest is the "
        f"private areas and the class defaults) | {_fmt_s(b['kernel'])} | 1 |",
        f"| `compute_stencils` with no occluders (an empty city: no ray marches) | {_fmt_s(b['kernel_open'])} | 1 |",
        f"| so the occlusion ray marches take about | {_fmt_s(max(occl, 0.0))} | difference |",
    ]
    if res.get("compile"):
        c = res["compile"]
        lines.append(f"| numba compile of the kernel (fresh process, empty NUMBA_CACHE_DIR: first call "
                     f"minus second, one region) | {_fmt_s(c['first'] - c['second'])} | 1 |")
    else:
        lines.append("| numba compile of the kernel | not measured (--quick or --no-compile) | |")
    lines += [
        f"| the kernel's first call in this process (numba's on-disk cache; one region) | "
        f"{_fmt_s(b['first_call'])} (second call {_fmt_s(b['second_call'])}) | 1 |",
        f"| scenario load, sphere model | {_fmt_s(_med(b['load_sphere']))} | median of {len(b['load_sphere'])} |",
        f"| scenario load, camera model, empty stencil cache (build and write included) | "
        f"{_fmt_s(b['load_camera_cold'])} | 1 |",
        f"| scenario load, camera model, stencils from the cache | {_fmt_s(_med(b['load_camera_cached']))} | "
        f"median of {len(b['load_camera_cached'])} |",
        "",
        f"Cache entry equal to a cold build: {'yes' if b['cache_equal'] else '**NO**'}.",
        "",
        "### Planner on the camera model's stencils, beside the sphere model (same world, same run)",
        "",
        "| model | SC-MP step median (p90, n steps) | episode | exact (8) | (8) objective |",
        "|---|---|---|---|---|",
    ]
    for name in ("sphere", "camera"):
        p = pl[name]
        p90 = _fmt_s(float(np.percentile(p["step"], 90))) if p["step"] else "n/a"
        lines.append(f"| {name} | {_fmt_s(_med(p['step']))} ({p90}, {len(p['step'])}) | {p['status']} | "
                     f"{_fmt_s(_med(p['exact']))} | {p['objective']:.4g} |")
    sph, cam = pl["sphere"], pl["camera"]
    lines += ["", f"Camera over sphere: SC-MP step {_med(cam['step']) / max(_med(sph['step']), 1e-12):.2f}x, "
              f"exact (8) {_med(cam['exact']) / max(_med(sph['exact']), 1e-12):.2f}x. SC-MP step: every "
              "`SCMP.step` of one `run_episode` from the world's prior and view radius; exact (8): "
              "`solve_full(..., with_camera=True)` with every region known, cost field built before timing "
              "(as `bench planner`), median of 3 after a warm-up.", "",
              "### Occlusion test: height-map march against Embree ray casts", ""]
    if not rays.get("pairs"):
        lines += ["No (point, camera) pairs in view on this world.", ""]
    else:
        n = rays["pairs"]
        lines += [
            f"{n:,} (ground point, camera cell) pairs from {rays['regions']} regions of `{res['world']}`: "
            "points of each region's private area (the model's lattice), camera cells in its candidate box, "
            "kept where some mode has the point in its recorded frame at >= the detect density; "
            f"{rays['visible_hm']:.1%} visible by the height map. Built in {_fmt_s(rays['pairs_s'])}.",
            "",
            "| method | rays/s | time for all pairs | set-up |",
            "|---|---|---|---|",
            f"| numba march on the 0.5 m height map ({rays['threads']} threads) | "
            f"**{_fmt_rate(n / rays['march'])}** | {_fmt_s(rays['march'])} | height map "
            f"{rays['hm_shape'][0]}x{rays['hm_shape'][1]} in {_fmt_s(rays['hm_s'])}; first call "
            f"(compile / numba cache) {_fmt_s(rays['march_first_s'])} |",
            f"| numba march, 1 thread | {_fmt_rate(n / rays['march_1'])} | {_fmt_s(rays['march_1'])} | |",
        ]
        if rays.get("embree"):
            lines += [
                f"| Embree via trimesh `RayMeshIntersector.intersects_location` (first hit) | "
                f"{_fmt_rate(n / rays['trimesh_s'])} | {_fmt_s(rays['trimesh_s'])} | meshes "
                f"({rays['faces']:,} faces) {_fmt_s(rays['mesh_s'])}, Embree scene {_fmt_s(rays['scene_s'])} |",
                f"| Embree via embreex directly (DISTANCE query, 1 thread) | "
                f"{_fmt_rate(n / rays['embreex_s'])} | {_fmt_s(rays['embreex_s'])} | the same scene |",
                "",
                f"Agreement (visible or not) between the height map and the meshes: **{rays['agree']:.2%}** "
                f"of the pairs; height map clear where a mesh ray hits: {rays['hm_only']:.2%}, the other way "
                f"round: {rays['mesh_only']:.2%} (the 0.5 m raster at walls, and the march skipping the "
                f"point's own raster cell). trimesh and embreex answers agree on {rays['tm_em_agree']:.2%}.",
            ]
            occl = max(b["kernel"] - b["kernel_open"], 0.0)
            lines += ["", f"Per ray, embreex on one thread runs at {rays['march_1'] / rays['embreex_s']:.2f}x the "
                      f"march's rate on one thread and {rays['march'] / rays['embreex_s']:.2f}x its rate on "
                      f"{rays['threads']} threads; trimesh's public API over the same scene at "
                      f"{rays['march'] / rays['trimesh_s']:.2f}x the {rays['threads']}-thread march's. In the cold build the marches take about "
                      f"{_fmt_s(occl)} of `compute_stencils`' {_fmt_s(b['kernel'])} (with and without occluders, "
                      "above, one run each: noisy on a loaded machine). With Embree the kernel would have to hand "
                      "its in-view (point, camera) pairs out of its loop and cast them in batches, after building "
                      f"the meshes ({_fmt_s(rays['mesh_s'])} unless cached) and the scene "
                      f"({_fmt_s(rays['scene_s'])})."]
        else:
            lines += ["| Embree (trimesh + embreex) | not measured: embreex is not installed "
                      "(`pip install embreex`, for this measurement only) | | |"]
        lines.append("")
    lines += ["### Goals", "", "| goal | measured | verdict |", "|---|---|---|"]
    lines += [f"| {g} | {m} | {v} |" for g, m, v in goals(res)]
    lines += ["", f"Settings: {s}.", ""]
    return lines


# ----------------------------------------------------------------------------- command

def settings(args) -> Preset:
    """The preset (QUICK with --quick, else FULL) with each given option in its place."""
    p = QUICK if getattr(args, "quick", False) else FULL
    vals = dict(cold=args.cold if args.cold is not None else p.cold,
                loads=args.loads if args.loads is not None else p.loads,
                scenario=args.scenario_loads if args.scenario_loads is not None else p.scenario,
                pairs=args.pairs if args.pairs is not None else p.pairs,
                regions=args.ray_regions if args.ray_regions is not None else p.regions,
                compile=p.compile and not getattr(args, "no_compile", False))
    for k in ("cold", "loads", "scenario", "regions"):
        if vals[k] < 1:
            raise UserError(f"--{k.replace('scenario', 'scenario-loads').replace('regions', 'ray-regions')} "
                            f"must be >= 1, got {vals[k]}")
    if vals["pairs"] < 0:
        raise UserError(f"--pairs must be >= 0, got {vals['pairs']}")
    return Preset(**vals)


def run(args) -> int:
    """``scmp-sim bench stencils``: options world, data_dir, cache_dir, cold, loads,
    scenario_loads, pairs, ray_regions, quick, no_compile, out."""
    preset = settings(args)
    if args.out != "-":
        parent = Path(args.out).resolve().parent
        if not parent.is_dir():
            raise UserError(f"--out: directory {parent} does not exist")
    t_all = time.perf_counter()
    load0 = load_average()
    sc, note = bench_world(args.world, args.data_dir)
    if sc.grid is None or sc.mission.world.n_regions == 0:
        raise UserError(f"world {sc.name!r} has no city with private regions: the camera model needs buildings")
    log(f"bench stencils: {sc.name}, {sc.mission.world.n_regions} regions, {preset}")
    if args.cache_dir:
        cache = Path(args.cache_dir)
        cache.mkdir(parents=True, exist_ok=True)
        tmp = None
    else:
        tmp = tempfile.TemporaryDirectory(prefix="scmp-stencils-")
        cache = Path(tmp.name)
    try:
        comp = None
        if preset.compile:
            log("  numba compile in a fresh process ...")
            comp = compile_in_child(sc.source, args.data_dir)
        build, csc = bench_build(sc, preset, cache, args.data_dir)
        log("  planner, sphere and camera ...")
        planners = {"sphere": bench_planner_on(sc), "camera": bench_planner_on(csc)}
        log(f"  ray test on {preset.pairs:,} pairs ...")
        rays = bench_rays(csc, preset.pairs, preset.regions) if preset.pairs else {"pairs": 0}
    finally:
        if tmp is not None:
            tmp.cleanup()
    import numba  # numba: heavy, for its thread count only

    res = dict(world=sc.name, note=note, shape=sc.grid.shape, build=build, planner=planners, rays=rays,
               compile=comp, threads=numba.get_num_threads(), total_s=time.perf_counter() - t_all,
               load=(load0, load_average()),
               settings=f"{preset.cold} cold builds, {preset.loads} cache loads, {preset.scenario} scenario "
                        f"loads per model, {preset.pairs:,} ray pairs from {preset.regions} regions")
    emit_section(args.out, SECTION, TITLE, markdown_lines(res))
    return 0


def _child_main(argv: list[str]) -> int:
    """``python -m scmp_sim.bench.stencils --child-compile WORLD [--data-dir D]`` (bench's own child)."""
    p = argparse.ArgumentParser(prog="scmp_sim.bench.stencils")
    p.add_argument("--child-compile", required=True)
    p.add_argument("--data-dir", default=None)
    a = p.parse_args(argv)
    return _child_compile(a.child_compile, a.data_dir)


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
