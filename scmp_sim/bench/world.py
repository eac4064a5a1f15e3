"""``scmp-sim bench world``: import + discretise + mesh time of a world, cold and cached.

Cold: the data files are parsed into a City, rasterised into the grid, and the meshes are built
into an empty cache folder. Cached: the same world loaded again, the meshes now read from the
cache. Each figure is the median over ``--repeats`` runs in this process (the OS file cache is
warm after the first run: "cold" means the project's mesh cache is empty, not the disk cache).
Times are wall seconds (``time.perf_counter``).
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from scmp_sim.bench.report import emit_section, log, section_head
from scmp_sim.errors import UserError
from scmp_sim.world.grid import discretise
from scmp_sim.world.scenario import load_scenario

SECTION = "world"
TITLE = "World import, grid and meshes"
DESCRIPTION = __doc__.splitlines()[0]


def _stage_times(world: str, ddir, cache: Path) -> dict:
    """One load of ``world`` with the mesh cache ``cache``: seconds per stage (load, discretise,
    mesh), whether the meshes came from the cache, and what was loaded."""
    # trimesh (meshes): heavy; `scmp-sim` imports this module to build its parser, so it loads when the bench runs
    from scmp_sim.world.mesh import build_meshes

    t0 = time.perf_counter()
    sc = load_scenario(world, ddir)  # import + discretise + mission
    t1 = time.perf_counter()
    g = discretise(sc.city, sc.grid.spec)  # discretise alone, timed again on its own
    t2 = time.perf_counter()
    ms = build_meshes(sc.city, cache)
    t3 = time.perf_counter()
    return {"load": t1 - t0, "discretise": t2 - t1, "mesh": t3 - t2, "cached": ms.from_cache,
            "buildings": len(sc.city.modelled()), "cells": int(g.obstacles.sum()), "name": sc.name,
            "shape": sc.grid.shape}


def run(args) -> int:
    """``scmp-sim bench world``: options world, data_dir, repeats, out."""
    if args.repeats < 1:
        raise UserError(f"--repeats must be >= 1, got {args.repeats}")
    cold, warm = [], []
    for r in range(args.repeats):
        with tempfile.TemporaryDirectory(prefix="scmp-mesh-") as d:
            cold.append(_stage_times(args.world, args.data_dir, Path(d)))
            warm.append(_stage_times(args.world, args.data_dir, Path(d)))
        log(f"  run {r + 1}: cold {sum(cold[-1][k] for k in ('load', 'mesh')):.2f} s, "
            f"cached {sum(warm[-1][k] for k in ('load', 'mesh')):.2f} s")
    if any(w["cached"] is False for w in warm) or any(c["cached"] for c in cold):
        raise UserError("mesh cache did not behave: a cold build hit the cache or a second load missed it")

    def med(rows, k):
        return statistics.median(x[k] for x in rows)

    info = cold[0]
    rows = []
    for label, rs in (("cold (empty mesh cache)", cold), ("cached", warm)):
        total = [x["load"] + x["mesh"] for x in rs]
        rows.append((label, med(rs, "load"), med(rs, "discretise"), med(rs, "mesh"), statistics.median(total)))
    lines = section_head(SECTION, TITLE, "scmp-sim bench world",
                         "scmp_sim/bench/world.py") + [
             f"- world: `{info['name']}`, grid {info['shape']}, {info['buildings']} modelled buildings, "
             f"{info['cells']} building cells; median of {args.repeats} runs",
             "- import + discretise = `load_scenario` (parse the files, classify, project, rasterise, build the "
             "planner world); discretise = the rasterisation alone; meshes = `build_meshes` (extrude, merge per "
             "class, export OBJ/GLB into the cache, or load them from it)", "",
             "| run | import + discretise | discretise alone | meshes | total |", "|---|---|---|---|---|"]
    for label, load, disc, mesh, total in rows:
        lines.append(f"| {label} | {load:.2f} s | {disc:.3f} s | {mesh:.2f} s | {total:.2f} s |")
    lines += ["", f"Cached over cold, meshes: {rows[0][3] / max(rows[1][3], 1e-9):.0f}x faster."]
    emit_section(args.out, SECTION, TITLE, lines)
    return 0
