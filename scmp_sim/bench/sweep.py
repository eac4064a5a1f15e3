"""``scmp-sim bench sweep``: experiment-sweep throughput, local process pool vs Dask.

The same seeded sweep (``scmp_sim.experiments.sweep``) is run on each executor into a fresh results file,
and the figure is episodes per minute of wall time, and per core (workers), so a user can size
a cluster: a cluster of N cores runs about N times the per-core figure (grid episodes are
independent; full-simulation episodes are too, past the one-off world/mesh/detector load per
worker that is measured separately here).

- grid: Table I conditions on seeded 10x10x10 random worlds (SC, PP, SC-MP, EXACT).
- full simulation: SC-MP missions on random-10 with oracle perception (the YOLO cost per frame
  is in the sil section), each with its grid episode.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from scmp_sim.cli import UserError

SECTION = "sweep"


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _run(tasks, executor_name: str, workers: int) -> dict:
    from scmp_sim.experiments.sweep import ResultsFile, make_executor, run_sweep

    with tempfile.TemporaryDirectory() as d:
        ex = make_executor(executor_name, workers)
        try:
            where = ex.describe()
            with ResultsFile(Path(d) / "results.jsonl") as rf:
                t0 = time.perf_counter()
                rep = run_sweep(tasks, rf, ex, progress=False)
                wall = time.perf_counter() - t0
                # a full-simulation task writes its grid episode beside the mission: count missions
                n = sum(1 for r in rf.records() if r.get("status_record") == "ok"
                        and not str(r["episode"]).endswith("/grid"))
        finally:
            ex.close()
    return {"where": where, "episodes": n, "wall": wall, "per_min": 60 * n / wall,
            "per_min_core": 60 * n / wall / workers, "failed": rep.failed_episodes, "workers": workers}


def run_sweep_bench(args) -> int:
    from scmp_sim.bench.planner import emit_section, section_head
    from scmp_sim.experiments.tables import table1_conditions
    from scmp_sim.experiments.tasks import grid_tasks, sim_tasks

    if args.grid_worlds < 1 or args.missions < 0:
        raise UserError("--grid-worlds must be >= 1 and --missions >= 0")
    try:
        import distributed  # noqa: F401  (is the cluster extra installed?)
        have_dask = True
    except ImportError:
        have_dask = False
    planners = ("SC", "PP", "SC-MP", "EXACT")
    grid = grid_tasks(table1_conditions(), args.grid_worlds, 11, planners)
    rows = []
    for name, workers in (("local", 1), ("local", 2), ("dask", 2)):
        if name == "dask" and not have_dask:
            continue
        _log(f"grid: {name} x{workers} ...")
        rows.append(("grid", _run(grid, name, workers)))
    if args.missions:
        sims = sim_tasks([("random-10", None, args.cache_dir, 100 + i, 3.0, 0.5, "SC-MP", "oracle", True, 240)
                          for i in range(args.missions)])
        for name, workers in (("local", 1), ("local", 2), ("dask", 2)):
            if name == "dask" and not have_dask:
                continue
            _log(f"full simulation: {name} x{workers} ...")
            rows.append(("full simulation", _run(sims, name, workers)))
    lines = section_head(SECTION, "Experiment sweeps", "scmp-sim bench sweep", "scmp_sim/bench/sweep.py") + [
             f"- grid: Table I conditions (6) x {args.grid_worlds} seeded worlds x {len(planners)} planners = "
             f"{sum(len(t.episodes) for t in grid)} episodes; full simulation: {args.missions} SC-MP missions on "
             "random-10 (oracle perception, compiled 240 Hz flight loop; the grid episode each writes beside it is "
             "not counted); results streamed to a fresh results.jsonl each time", "",
             "| episodes | executor | workers | episodes run | wall | episodes/min | per core (episodes/min) |",
             "|---|---|---|---|---|---|---|"]
    base = {}
    for kind, r in rows:
        base.setdefault(kind, r["per_min_core"])
        lines.append(f"| {kind} | {r['where']} | {r['workers']} | {r['episodes']} | {r['wall']:.1f} s | "
                     f"{r['per_min']:,.0f} | {r['per_min_core']:,.0f} ({r['per_min_core'] / base[kind]:.2f} of "
                     f"local x1) |")
    lines += ["", "Per-core figures are what to multiply by a cluster's core count. Dask pays a start-up "
              "(LocalCluster, worker imports) inside its wall time here, which small sweeps feel and large ones "
              "do not; full-simulation workers load the world, meshes and detector once each "
              "(scmp_sim/experiments/tasks.py), not per episode. This machine is shared: medians of repeated runs and "
              "the ratios in the same run are the figures to trust."]
    emit_section(args.out, SECTION, "Experiment sweeps", lines)
    return 0


def add_sweep_bench(sub) -> None:
    q = sub.add_parser("sweep", help="experiment sweep throughput, local vs Dask (episodes/min, per core)",
                       description=__doc__.splitlines()[0])
    q.add_argument("--grid-worlds", type=int, default=60, help="worlds per Table I condition (default 60)")
    q.add_argument("--missions", type=int, default=4, help="full-simulation missions (default 4; 0 skips)")
    q.add_argument("--cache-dir", default=None, help="mesh cache (default $SCMP_CACHE_DIR or ~/.cache/scmp-sim)")
    q.add_argument("--out", default="BENCHMARKS.md", help="markdown file to update; '-' for none")
    q.set_defaults(func=run_sweep_bench)
