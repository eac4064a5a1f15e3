"""``scmp-sim bench sweep``: experiment-sweep throughput, local process pool vs Dask.

The same seeded sweep (``scmp_sim.experiments.sweep``) is run on each executor into a fresh results file,
and the figure is episodes per minute of wall time, and per core (workers), so a user can size
a cluster: a cluster of N cores runs about N times the per-core figure (grid episodes are
independent; full-simulation episodes are too, past the one-off world/mesh/detector load per
worker that is measured separately here).

- grid: Table I conditions on seeded 10x10x10 random worlds (SC, PP, SC-MP, EXACT).
- full simulation: SC-MP missions on random-10 with oracle perception (the YOLO cost per frame
  is in the sil section), each with its grid episode.
- profiles: the grid sweep under ``--profile paper`` and ``--profile paper-code`` (the authors'
  code's choices, ``scmp_sim/data/profiles.toml``) on the same executor, medians of repeats, so
  the claim that paper-code runs in about table1's time is measured in one run.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from scmp_sim.bench.report import emit_section, log, section_head
from scmp_sim.command_defaults import GRID_EXPERIMENT, SIM_EXPERIMENT
from scmp_sim.errors import UserError
from scmp_sim.experiments.sweep import ResultsFile, make_executor, run_sweep
from scmp_sim.experiments.conditions import table1_conditions
from scmp_sim.experiments.profiles import load_profiles
from scmp_sim.experiments.tasks import grid_tasks, sim_tasks

SECTION = "sweep"
TITLE = "Experiment sweeps"
DESCRIPTION = __doc__.splitlines()[0]
#: The grid sweep's planners (the grid experiment's) and the executors (name, workers) each sweep runs on.
PLANNERS = GRID_EXPERIMENT.planners
EXECUTORS = (("local", 1), ("local", 2), ("dask", 2))
#: The profiles compared, the first the baseline; the executor they run on.
PROFILES = ("paper", "paper-code")
PROFILE_EXECUTOR = ("local", 2)


def _run(tasks, executor_name: str, workers: int) -> dict:
    """Run ``tasks`` on one executor into a fresh results file: where it ran, missions or
    episodes done, wall s, episodes per minute (and per worker), failed episodes."""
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


def _have_dask() -> bool:
    """Whether the cluster extra (dask.distributed) is installed."""
    try:
        import distributed  # noqa: F401  (dask: heavy and optional, only probed here)
    except ImportError:
        return False
    return True


def run(args) -> int:
    """``scmp-sim bench sweep``: options grid_worlds, missions, profile_repeats, cache_dir, out."""
    if args.grid_worlds < 1 or args.missions < 0 or args.profile_repeats < 0:
        raise UserError("--grid-worlds must be >= 1, --missions and --profile-repeats >= 0")
    executors = [(name, workers) for name, workers in EXECUTORS if name != "dask" or _have_dask()]
    grid = grid_tasks(table1_conditions(), args.grid_worlds, 11, PLANNERS)
    sweeps = [("grid", grid)]
    if args.missions:
        sweeps.append(("full simulation", sim_tasks([
            ("random-10", None, args.cache_dir, 100 + i, 3.0, 0.5, "SC-MP", SIM_EXPERIMENT.perception, True, 240)
            for i in range(args.missions)])))
    rows = []
    for kind, tasks in sweeps:
        for name, workers in executors:
            log(f"{kind}: {name} x{workers} ...")
            rows.append((kind, _run(tasks, name, workers)))
    lines = section_head(SECTION, TITLE, "scmp-sim bench sweep", "scmp_sim/bench/sweep.py") + [
             f"- grid: Table I conditions (6) x {args.grid_worlds} seeded worlds x {len(PLANNERS)} planners = "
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
    if args.profile_repeats:
        profiles = load_profiles()
        walls = {}
        for name in PROFILES:
            tasks = grid_tasks(table1_conditions(), args.grid_worlds, 11, PLANNERS, profiles[name])
            log(f"grid, profile {name}: {args.profile_repeats} run(s) ...")
            walls[name] = [_run(tasks, *PROFILE_EXECUTOR)["wall"] for _ in range(args.profile_repeats)]
        n = sum(len(t.episodes) for t in grid)
        lines += ["", f"Profiles (`experiment table1 --profile NAME`): the same grid sweep ({n} episodes) on "
                  f"{PROFILE_EXECUTOR[0]} x{PROFILE_EXECUTOR[1]}, median of {args.profile_repeats} run(s) each, "
                  "in this run:", "", "| profile | median wall | runs | episodes/min | wall / paper's |",
                  "|---|---|---|---|---|"]
        base = statistics.median(walls[PROFILES[0]])
        for name in PROFILES:
            med = statistics.median(walls[name])
            lines.append(f"| {name} | {med:.1f} s | {', '.join(f'{w:.1f}' for w in walls[name])} | "
                         f"{60 * n / med:,.0f} | {med / base:.2f} |")
    lines += ["", "Per-core figures are what to multiply by a cluster's core count. Dask pays a start-up "
              "(LocalCluster, worker imports) inside its wall time here, which small sweeps feel and large ones "
              "do not; full-simulation workers load the world, meshes and detector once each "
              "(scmp_sim/experiments/workers.py), not per episode. This machine is shared: medians of repeated runs and "
              "the ratios in the same run are the figures to trust."]
    emit_section(args.out, SECTION, TITLE, lines)
    return 0
