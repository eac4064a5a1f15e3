"""``scmp-sim experiment table1|table2|fig3 [--sim]``: the paper's Section V.B evaluation.

Grid mode flies PP, SC, SC-MP and EXACT on the same seeded random worlds under every condition
of the table or figure; ``--sim`` flies the experiment's (R, ER) conditions in the full
simulation on listed worlds, each mission beside its grid episode. Both run as a resumable
sweep (``OUT/results.jsonl``) on a local process pool or Dask. This module checks the options
and calls :mod:`scmp_sim.experiments.driver`, then prints what it returns.

Imports: :mod:`scmp_sim.cli.options`, :mod:`scmp_sim.experiments`, :mod:`scmp_sim.sensing.factory`,
:mod:`scmp_sim.world.defaults`, :mod:`scmp_sim.errors`.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from scmp_sim.cli import options
from scmp_sim.errors import UserError
from scmp_sim.experiments.conditions import (COUPLINGS, DEFAULT_PLANNERS, EXPERIMENTS, GRID_DEFAULT_RUNS,
                                             SIM_DEFAULT_RUNS, SIM_DEFAULT_WORLDS, parse_planners, sim_conditions)
from scmp_sim.experiments.driver import (RESULTS_FILE, ExperimentOutput, SweepOptions, grid_experiment,
                                         sim_experiment)
from scmp_sim.sensing.factory import PERCEPTIONS
from scmp_sim.world.defaults import load_world


def _sweep_options(args, jobs: int) -> SweepOptions:
    """The executor options, checked (one line for a bad combination)."""
    if args.executor not in ("local", "dask"):
        raise UserError(f"--executor must be local or dask, got {args.executor!r}")
    if args.scheduler and args.executor != "dask":
        raise UserError("--scheduler needs --executor dask")
    return SweepOptions(executor=args.executor, jobs=jobs, scheduler=args.scheduler, dashboard=args.dashboard,
                        progress=not args.no_progress, retry_failed=args.retry_failed, fresh=args.fresh)


def _print(res: ExperimentOutput) -> int:
    for block in res.blocks:
        print(block)
    for line in res.failures:
        print(line, file=sys.stderr)
    return 0


def _check_runs(runs: int) -> int:
    if runs < 1:
        raise UserError(f"--runs must be >= 1, got {runs}")
    return runs


def cmd_experiment(args) -> int:
    """``scmp-sim experiment NAME``: the grid experiment (``--sim``: :func:`cmd_experiment_sim`)."""
    if args.sim:
        return cmd_experiment_sim(args)
    if args.worlds:
        raise UserError("--worlds needs --sim (the grid experiment draws random worlds)")
    runs = _check_runs(args.runs if args.runs is not None else GRID_DEFAULT_RUNS)
    jobs = args.jobs if args.jobs and args.jobs > 0 else (os.cpu_count() or 1)
    planners = parse_planners(args.planners)
    opts = _sweep_options(args, jobs)
    out = Path(args.out) if args.out else Path("out") / args.name
    return _print(grid_experiment(args.name, runs, args.seed, planners, out, opts))


def _parse_conditions(text: str) -> list[tuple[float, float]]:
    """--conditions: R:ER pairs (R >= 0 cells, ER in [0, 1])."""
    try:
        conds = [(float(a), float(b)) for a, b in (c.split(":") for c in text.split(",") if c.strip())]
    except ValueError:
        raise UserError(f"--conditions must be R:ER pairs such as 3:0.3,3:0.7, got {text!r}") from None
    for r, e in conds:
        if r < 0 or not 0 <= e <= 1:
            raise UserError(f"--conditions: R must be >= 0 and ER in [0, 1], got {r:g}:{e:g}")
    return conds


def cmd_experiment_sim(args) -> int:
    """``scmp-sim experiment NAME --sim``: the experiment's (R, ER) conditions flown in the full
    simulation on each world of --worlds, each mission paired with its grid episode (same world,
    same prior map), so the grid model's figures can be checked against physics + perception."""
    runs = _check_runs(args.runs if args.runs is not None else SIM_DEFAULT_RUNS)
    worlds = [w.strip() for w in (args.worlds or SIM_DEFAULT_WORLDS).split(",") if w.strip()]
    if not worlds:
        raise UserError("--worlds: no world given")
    perceptions = [p.strip().lower() for p in args.perception.split(",") if p.strip()]
    for p in perceptions:
        if p not in PERCEPTIONS:
            raise UserError(f"--perception: {p!r} is not one of {', '.join(PERCEPTIONS)}")
    if args.coupling not in COUPLINGS:
        raise UserError(f"--coupling must be on, off or both, got {args.coupling!r}")
    planners = parse_planners(args.planners)
    for w in worlds:
        sc = load_world(w, args.data_dir)        # fails fast, one line, before anything flies
        if sc.city is None:
            raise UserError(f"--worlds: {w} is a pure grid world with no city to fly in")
    out = Path(args.out) if args.out else Path("out") / f"{args.name}-sim"
    conds = _parse_conditions(args.conditions) if args.conditions else sim_conditions(args.name)
    jobs = args.jobs if args.jobs and args.jobs > 0 else 1
    opts = _sweep_options(args, jobs)
    return _print(sim_experiment(args.name, worlds, runs, args.seed, planners, perceptions, args.coupling, conds,
                                 args.data_dir, args.cache_dir, out, opts))


def register(sub) -> None:
    p = sub.add_parser("experiment", help="grid-level evaluation of Section V.B (Tables I, II, Fig. 3)",
                       description="Run PP, SC, SC-MP and EXACT on the same seeded random worlds.")
    p.add_argument("name", choices=sorted(EXPERIMENTS), help="which table or figure to reproduce")
    p.add_argument("--runs", type=int, default=None,
                   help=f"worlds per condition (default {GRID_DEFAULT_RUNS}; with --sim: prior-map seeds per world "
                        f"and condition, default {SIM_DEFAULT_RUNS})")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--jobs", type=int, default=0, help="worker processes (default: all cores)")
    p.add_argument("--planners", default=",".join(DEFAULT_PLANNERS),
                   help=f"comma-separated planners (default {','.join(DEFAULT_PLANNERS)}; also EXACT-NOCAM)")
    p.add_argument("--out", default=None, help="output folder (default out/<name>)")
    options.no_progress(p)
    p.add_argument("--sim", action="store_true",
                   help="fly the conditions in the full simulation (physics + camera + perception) on --worlds, "
                        "each mission beside its grid episode")
    p.add_argument("--worlds", default=None, help=f"--sim: comma-separated worlds (default {SIM_DEFAULT_WORLDS})")
    p.add_argument("--perception", default="oracle", help="--sim: oracle and/or yolo, comma-separated (default oracle)")
    p.add_argument("--coupling", default="on",
                   help="--sim: camera coupling on (the gimbal really moves), off (perception through the nominal "
                        "camera) or both (default on)")
    p.add_argument("--conditions", default=None,
                   help="--sim: R:ER pairs instead of the experiment's, e.g. 3:0.3,3:0.7")
    options.data_dir(p, "--sim: ")
    options.cache_dir(p, "--sim: ")
    p.add_argument("--executor", default="local",
                   help="local (a process pool of --jobs workers, the default) or dask (dask.distributed)")
    p.add_argument("--scheduler", default=None,
                   help="--executor dask: an existing scheduler, e.g. tcp://host:8786 (default: a LocalCluster "
                        "of --jobs workers on 127.0.0.1)")
    p.add_argument("--dashboard", default=None,
                   help="--executor dask without --scheduler: serve the Dask dashboard at this address, e.g. "
                        "127.0.0.1:8787 (default: no dashboard)")
    p.add_argument("--retry-failed", action="store_true", help="run again the episodes recorded as failed")
    p.add_argument("--fresh", action="store_true",
                   help=f"start over: delete OUT/{RESULTS_FILE} first (default: resume it, skipping done episodes)")
    p.set_defaults(func=cmd_experiment)
