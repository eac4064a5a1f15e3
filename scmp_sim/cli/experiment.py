"""``scmp-sim experiment table1|table2|fig3 [--sim]`` (the paper's Section V.B evaluation) and
``scmp-sim experiment city [--sim K]`` (real cities under the camera risk model).

Grid mode flies PP, SC, SC-MP and EXACT on the same seeded random worlds under every condition
of the table or figure; ``--sim`` flies the experiment's (R, ER) conditions in the full
simulation on listed worlds, each mission beside its grid episode. ``city`` flies them on real
city worlds, many start/goal pairs and prior maps each, and reports seconds at each DORI level;
``--sim K`` flies K pairs per world (SC-MP, PP) in the SIL loop with YOLO beside them. All run as
a resumable sweep (``OUT/results.jsonl``) on a local process pool or Dask. This module checks the
options and calls :mod:`scmp_sim.experiments.driver`, then prints what it returns.

``--risk-model``: table1/table2/fig3 draw random voxel worlds and keep the paper's sphere model
(``camera`` is refused there: a voxel world has no yards); with ``--sim`` it applies to the listed
worlds; ``city`` defaults to ``camera``.

Imports: :mod:`scmp_sim.cli.options`, :mod:`scmp_sim.experiments`, :mod:`scmp_sim.sensing.factory`,
:mod:`scmp_sim.world.defaults`, :mod:`scmp_sim.errors`.
"""

from __future__ import annotations

import argparse
import os
import sys
import zlib
from pathlib import Path

from planner.online import PLANNERS
from planner.sensing import SENSING_MODELS

from scmp_sim.cli import options
from scmp_sim.cli.worlds import load_world, print_world_warnings
from scmp_sim.command_defaults import (ABLATION, CITY_EXPERIMENT, CITY_SIM_PLANNERS, GRID_EXPERIMENT,
                                       SIM_EXPERIMENT)
from scmp_sim.errors import UserError
from scmp_sim.experiments.city import (CITY_DEFAULT_MINUTES, CITY_DEFAULT_RUNS, CITY_DEFAULT_WORLDS,
                                       CITY_FALLBACK_WORLD)
from scmp_sim.experiments.conditions import (COUPLINGS, EXPERIMENTS, GRID_DEFAULT_RUNS, SIM_DEFAULT_RUNS,
                                             SIM_DEFAULT_WORLDS, sim_conditions)
from scmp_sim.experiments.driver import (RESULTS_FILE, ExperimentOutput, SweepOptions, ablation_experiment,
                                         city_experiment, grid_experiment, sim_experiment)
from scmp_sim.experiments.profiles import label as profile_label
from scmp_sim.experiments.profiles import load_profiles, resolve
from scmp_sim.resources import data_dir as resolve_data_dir
from scmp_sim.sensing.factory import PERCEPTIONS
from scmp_sim.world.noise import NOISE_MODELS
from scmp_sim.world.risk_model import RISK_MODELS

#: The experiment names: the paper's (EXPERIMENTS), the Table I ablation and the city experiment.
NAMES = (*sorted(EXPERIMENTS), "ablation", "city")
#: ablation: the fixed worlds of paper-code.
ABLATION_MAPS = 5


def _planners(args, family) -> tuple[str, ...]:
    """``--planners`` (names or aliases, canonical names out), else the family's default."""
    return PLANNERS.parse_list(args.planners) if args.planners else family.planners


def _needs_city(risk_model: str) -> bool:
    """Whether ``--risk-model`` names a model that needs buildings and yards (an unknown name is
    the registry's one-line error)."""
    return RISK_MODELS.capabilities(risk_model).needs_city


def _check_grid_sensing(args, family) -> None:
    """The paper's grid experiments draw random voxel worlds and sense with ``family.sensing``
    only (the view radius R is their axis): another ``--sensing`` is a one-line error."""
    if args.sensing and SENSING_MODELS.canonical(args.sensing) != family.sensing:
        raise UserError(f"--sensing {args.sensing}: {args.name} senses with {family.sensing} only (the paper's grid "
                        "model on random voxel worlds, which have no buildings to see); use it with --sim --worlds "
                        "CITY, or run `scmp-sim experiment city`")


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


def _sim_arg(text: str):
    """``--sim [K]``: a bare flag ("on", argparse's const) or, for ``city``, K >= 0 pairs per world."""
    if text == "on":
        return text
    try:
        k = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"takes no value or a number of runs K >= 0 (experiment city), "
                                         f"got {text!r}") from None
    if k < 0:
        raise argparse.ArgumentTypeError(f"K must be >= 0, got {k}")
    return k


def cmd_experiment(args) -> int:
    """``scmp-sim experiment NAME``: the grid experiment (``--sim``: :func:`cmd_experiment_sim`;
    ``city``: :func:`cmd_experiment_city`)."""
    if args.name == "city":
        if args.profile or args.set:
            raise UserError("--profile and --set are for table1, table2, fig3 and ablation (the paper's grid worlds)")
        return cmd_experiment_city(args)
    if args.name == "ablation":
        return cmd_experiment_ablation(args)
    if args.sim not in (None, "on"):
        raise UserError(f"--sim K is for experiment city; {args.name} takes --sim with no value")
    if args.sim:
        if args.profile or args.set:
            raise UserError("--profile and --set are for the grid experiment (without --sim)")
        return cmd_experiment_sim(args)
    _check_grid_sensing(args, GRID_EXPERIMENT)
    if args.risk_model and _needs_city(args.risk_model):
        raise UserError(f"--risk-model {args.risk_model} needs a city (buildings and their yards); {args.name} draws "
                        "random voxel worlds with none: use it with --sim --worlds CITY, or run `scmp-sim experiment "
                        "city`")
    _check_no_noise(args, f"{args.name} draws random voxel worlds")
    if args.worlds:
        raise UserError("--worlds needs --sim (the grid experiment draws random worlds)")
    if args.layer is not None:
        raise UserError("--layer is for experiment city")
    runs = _check_runs(args.runs if args.runs is not None else GRID_DEFAULT_RUNS)
    jobs = args.jobs if args.jobs and args.jobs > 0 else (os.cpu_count() or 1)
    planners = _planners(args, GRID_EXPERIMENT)
    opts = _sweep_options(args, jobs)
    profiles = load_profiles()
    choices = resolve(args.profile, args.set, profiles)
    label = profile_label(args.profile, choices, profiles)
    out = Path(args.out) if args.out else Path("out") / _out_name(args.name, args.profile, choices, profiles)
    return _print(grid_experiment(args.name, runs, args.seed, planners, out, opts, choices,
                                  None if label == "paper" else label))


def _out_name(name: str, profile: str | None, choices, profiles) -> str:
    """out/<name> for the paper, out/<name>-<profile> for another profile, and a short digest of
    the choices where --set changed some (so runs never overwrite each other's tables)."""
    base = name if (profile or "paper") == "paper" else f"{name}-{profile}"
    if choices == resolve(profile, None, profiles):
        return base
    return f"{base}-set{zlib.crc32(','.join(f'{k}={v}' for k, v in sorted(choices.changed().items())).encode()):08x}"


def cmd_experiment_ablation(args) -> int:
    """``scmp-sim experiment ablation``: Table I under the paper, paper-code and each choice alone."""
    if args.sim or args.worlds or args.layer is not None or (args.risk_model and _needs_city(args.risk_model)):
        raise UserError("experiment ablation flies the paper's grid worlds only (no --sim, --worlds, --layer or "
                        "--risk-model camera)")
    if args.profile or args.set:
        raise UserError("experiment ablation runs every profile variant itself (no --profile or --set)")
    _check_no_noise(args, "experiment ablation flies the paper's grid worlds")
    _check_grid_sensing(args, ABLATION)
    runs = _check_runs(args.runs if args.runs is not None else GRID_DEFAULT_RUNS)
    jobs = args.jobs if args.jobs and args.jobs > 0 else (os.cpu_count() or 1)
    planners = _planners(args, ABLATION)
    opts = _sweep_options(args, jobs)
    out = Path(args.out) if args.out else Path("out") / "ablation"
    return _print(ablation_experiment(runs, args.seed, planners, out, opts, load_profiles(), ABLATION_MAPS))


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
    perceptions = list(PERCEPTIONS.parse_list(args.perception or SIM_EXPERIMENT.perception))
    if args.coupling not in COUPLINGS:
        raise UserError(f"--coupling must be on, off or both, got {args.coupling!r}")
    planners = _planners(args, SIM_EXPERIMENT)
    if any(v is not None for v in options.noise_kwargs(args).values()):
        raise UserError("--noise-model, --noise-weight and --time-of-day are for experiment city (the table "
                        "experiments' --sim missions fly the worlds' own noise model)")
    for w in worlds:
        sc = load_world(w, args.data_dir, risk_model=args.risk_model, sensing=args.sensing)  # one line, before flying
        if sc.city is None:
            raise UserError(f"--worlds: {w} is a pure grid world with no city to fly in")
    out = Path(args.out) if args.out else Path("out") / f"{args.name}-sim"
    conds = _parse_conditions(args.conditions) if args.conditions else sim_conditions(args.name)
    jobs = args.jobs if args.jobs and args.jobs > 0 else 1
    opts = _sweep_options(args, jobs)
    return _print(sim_experiment(args.name, worlds, runs, args.seed, planners, perceptions, args.coupling, conds,
                                 args.data_dir, args.cache_dir, out, opts, risk_model=args.risk_model,
                                 sensing=args.sensing))


def _city_worlds(args) -> tuple[list[str], dict[str, str]]:
    """--worlds, else portland-gateway-100 and -50 where their data directory is there, else the
    embedded default city (with a note saying so)."""
    if args.worlds:
        worlds = [w.strip() for w in args.worlds.split(",") if w.strip()]
        if not worlds:
            raise UserError("--worlds: no world given")
        return worlds, {}
    ddir = resolve_data_dir(args.data_dir)
    # the Portland worlds read portland/1n2e34[a-d].osm from the data directory
    if ddir is not None and all((Path(ddir) / "portland" / f"1n2e34{q}.osm").exists() for q in "abcd"):
        return list(CITY_DEFAULT_WORLDS), {}
    note = (f" [stand-in: the embedded synthetic city; no Portland data in {ddir or 'the data directory'} "
            "(--data-dir or $SCMP_DATA_DIR)]")
    return [CITY_FALLBACK_WORLD], {CITY_FALLBACK_WORLD: note}


def cmd_experiment_city(args) -> int:
    """``scmp-sim experiment city``: the planners on real city worlds (see the module docstring)."""
    runs = _check_runs(args.runs if args.runs is not None else CITY_DEFAULT_RUNS)
    if args.layer is not None and args.layer < 0:
        raise UserError(f"--layer must be >= 0, got {args.layer}")
    if args.conditions or args.coupling != "on":
        raise UserError("--conditions and --coupling are for the table experiments' --sim; experiment city flies "
                        "the worlds' own view radius and exploration rate, camera coupled")
    sim = 0 if args.sim is None else (1 if args.sim == "on" else args.sim)
    perceptions = PERCEPTIONS.parse_list(args.perception or CITY_EXPERIMENT.perception)
    if len(perceptions) != 1:
        raise UserError(f"--perception: experiment city flies one perception kind, got {args.perception!r}")
    perception = perceptions[0]
    planners = _planners(args, CITY_EXPERIMENT)
    risk_model = RISK_MODELS.canonical(args.risk_model or CITY_EXPERIMENT.risk_model)
    noise = options.noise_kwargs(args)
    if noise["noise_model"] is None and not args.risk_model:
        noise["noise_model"] = CITY_EXPERIMENT.noise_model
    worlds, notes = _city_worlds(args)
    for w in worlds:
        from scmp_sim.experiments.workers import cached_world  # trimesh via world.mesh: keep `--help` fast

        sc = cached_world(w, args.data_dir, risk_model, args.sensing, noise)   # one line, before anything runs; reused
        print_world_warnings(sc)
        if sc.city is None or sc.grid is None:
            raise UserError(f"--worlds: {w} is a pure grid world with no city (experiment city needs buildings)")
    jobs = args.jobs if args.jobs and args.jobs > 0 else (os.cpu_count() or 1)
    opts = _sweep_options(args, jobs)
    out = Path(args.out) if args.out else Path("out") / (("city" if risk_model == CITY_EXPERIMENT.risk_model
                                                          else f"city-{risk_model}") + _noise_suffix(sc, args))
    return _print(city_experiment(worlds, runs, args.seed, planners, risk_model, args.data_dir, args.cache_dir, out,
                                  opts, sim_runs=sim, perception=perception, notes=notes, layer=args.layer,
                                  sensing=args.sensing, noise=noise))


def _noise_suffix(sc, args) -> str:
    """The output folder's suffix for noise settings other than the defaults (so that runs with
    another noise model, weight or time of day never resume each other's episodes)."""
    parts = []
    if args.noise_model is not None:
        parts.append(f"noise-{sc.noise_model}")
    if args.noise_weight is not None:
        parts.append(f"w{args.noise_weight:g}")
    if args.time_of_day is not None:
        parts.append(sc.time_of_day)
    return "".join(f"-{p}" for p in parts)


def _check_no_noise(args, what: str) -> None:
    """The grid experiments' random voxel worlds have no yards: a noise model that prices presence
    there, or a weight or time of day for one, is a one-line error."""
    if args.noise_model is not None and NOISE_MODELS.get(args.noise_model).capabilities.needs_city:
        cityless = ", ".join(n for n in NOISE_MODELS if not NOISE_MODELS[n].capabilities.needs_city)
        raise UserError(f"--noise-model {args.noise_model} needs a city (buildings and their yards); {what}, which "
                        f"have none: use --noise-model {cityless}")
    if args.noise_weight is not None or args.time_of_day is not None:
        raise UserError(f"--noise-weight and --time-of-day are for a noise model with yards; {what}, which have none")


def register(sub) -> None:
    p = sub.add_parser("experiment", help="grid-level evaluation of Section V.B (Tables I, II, Fig. 3) and on "
                                          "real cities (city)",
                       description="Run PP, SC, SC-MP and EXACT on the same seeded random worlds (table1, table2, "
                                   "fig3), or on real city worlds under the camera risk model (city: start/goal "
                                   "pairs and prior maps per world, seconds at each DORI level).")
    p.add_argument("name", choices=NAMES, help="which table or figure to reproduce; ablation (Table I under the "
                                               "paper, the authors' code and each of its choices alone); or city")
    p.add_argument("--runs", type=int, default=None,
                   help=f"worlds per condition (default {GRID_DEFAULT_RUNS}; with --sim: prior-map seeds per world "
                        f"and condition, default {SIM_DEFAULT_RUNS}; city: start/goal pairs per world, each with its "
                        f"own prior map, default {CITY_DEFAULT_RUNS}: the default city command takes about "
                        f"{CITY_DEFAULT_MINUTES} minutes on 2 cores)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--profile", default=None,
                   help="table1/table2/fig3: the evaluation's choices, paper (default: the set-up as the paper "
                        "states it) or paper-code (as the authors' public code does it); scmp_sim/data/profiles.toml "
                        "lists each choice with its source")
    p.add_argument("--set", default=None, metavar="NAME=VALUE,...",
                   help="change named choices on top of the profile, e.g. objective=per-step,fixed_map=on "
                        "(the names and values are in planner/choices.py)")
    p.add_argument("--jobs", type=int, default=0, help="worker processes (default: all cores)")
    options.planners(p, GRID_EXPERIMENT, f" (ablation: {','.join(ABLATION.planners)}; city: "
                                         f"{','.join(CITY_EXPERIMENT.planners)})")
    options.risk_model(p, None, f"{GRID_EXPERIMENT.risk_model} for table1/table2/fig3 (a model that needs a city: "
                                f"with --sim only), {CITY_EXPERIMENT.risk_model} for city, the world file's with --sim")
    options.noise(p, None)
    options.sensing(p, None, f"{GRID_EXPERIMENT.sensing} for table1/table2/fig3 and ablation (their only one), the "
                             "risk model's for city (camera: camera, sphere: radius), the world file's with --sim")
    p.add_argument("--out", default=None,
                   help="output folder (default out/<name>; --sim: out/<name>-sim; city --risk-model sphere: "
                        "out/city-sphere; city with noise settings: -noise-NAME, -wW, -night appended)")
    options.no_progress(p)
    p.add_argument("--sim", nargs="?", const="on", default=None, type=_sim_arg, metavar="K",
                   help="fly the conditions in the full simulation (physics + camera + perception) on --worlds, "
                        "each mission beside its grid episode; city: --sim K flies K of the runs per world "
                        f"({', '.join(CITY_SIM_PLANNERS)}, YOLO) in the SIL loop and reports the measured seconds at "
                        "each DORI level beside the modelled ones (bare --sim: K = 1)")
    p.add_argument("--worlds", default=None,
                   help=f"--sim: comma-separated worlds (default {SIM_DEFAULT_WORLDS}); city: default "
                        f"{','.join(CITY_DEFAULT_WORLDS)} (needs the data directory; else the embedded city, flagged)")
    p.add_argument("--perception", default=None,
                   help=f"--sim: perception kinds, comma-separated, of {PERCEPTIONS.names_text()} (default "
                        f"{SIM_EXPERIMENT.perception}); city: one (default {CITY_EXPERIMENT.perception})")
    p.add_argument("--coupling", default="on",
                   help="--sim: camera coupling on (the gimbal really moves), off (perception through the nominal "
                        "camera) or both (default on)")
    p.add_argument("--layer", type=int, default=None,
                   help="city: the grid layer the start/goal pairs are flown on (default: the layer of each world's "
                        "own start; the Portland worlds' is 0, 5 m up, the embedded city's 1, 15 m up)")
    p.add_argument("--conditions", default=None,
                   help="--sim: R:ER pairs instead of the experiment's, e.g. 3:0.3,3:0.7")
    options.data_dir(p, "--sim and city: ")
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
