"""``scmp-sim bench NAME``: the timing benchmarks' argparse faces.

One subcommand per entry of :data:`scmp_sim.bench.BENCHES`, in its order, with that
benchmark's options (declared below, shared ones through :mod:`scmp_sim.cli.options`) and
``func`` = the bench module's ``run(args) -> int``. The module gives the description
(``DESCRIPTION``) and the section title ``--out`` names (``TITLE``).
"""

from __future__ import annotations

import argparse
import importlib
from types import ModuleType
from typing import Callable

from scmp_sim.bench import BENCHES
from scmp_sim.bench.report import DEFAULT_WORLD, FALLBACK_WORLD
from scmp_sim.cli import options
from scmp_sim.command_defaults import FLIGHT
from scmp_sim.resources import DEFAULT_WEIGHTS


def _sim_world(q) -> None:
    """``--world`` of the benchmarks that fly (with the synthetic fallback of bench_world)."""
    q.add_argument("--world", default=DEFAULT_WORLD,
                   help=f"world (default {DEFAULT_WORLD}; {FALLBACK_WORLD} when no data directory)")


def _planner(q, m: ModuleType) -> None:
    full, quick = m.FULL, m.QUICK
    q.add_argument("--sizes", default=None,
                   help=f"comma-separated grid sizes XxYxZ (default {full.sizes})")
    q.add_argument("--repeats", type=int, default=None,
                   help=f"worlds per size, median taken (default {full.repeats})")
    q.add_argument("--cap", type=float, default=None,
                   help=f"wall-time cap in seconds for the heap baseline (default {full.cap:g})")
    q.add_argument("--episodes", type=int, default=None,
                   help=f"grid episodes for the throughput figure, split over --jobs (default {full.episodes}; "
                        "0 skips)")
    q.add_argument("--jobs", type=int, default=None,
                   help="worker processes for the throughput figure (default os.cpu_count())")
    q.add_argument("--seed", type=int, default=0, help="base seed of the worlds (default 0)")
    options.bench_out(q, m.TITLE)
    q.add_argument("--quick", action="store_true",
                   help=f"tiny settings for tests (sizes {quick.sizes}, {quick.repeats} repeats, "
                        f"cap {quick.cap:g} s, {quick.episodes} episodes)")


def _world(q, m: ModuleType) -> None:
    q.add_argument("--world", default=DEFAULT_WORLD, help=f"world name or file (default {DEFAULT_WORLD})")
    options.data_dir(q)
    q.add_argument("--repeats", type=int, default=3, help="runs, median taken (default 3)")
    options.bench_out(q, m.TITLE)


def _sim(q, m: ModuleType) -> None:
    _sim_world(q)
    options.data_dir(q)
    q.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per loop (default 20)")
    q.add_argument("--frames", type=int, default=10, help="frames per renderer and size (default 10)")
    options.cache_dir(q)
    options.bench_out(q, m.TITLE)


def _perception(q, m: ModuleType) -> None:
    q.add_argument("--weights", default=str(DEFAULT_WEIGHTS), help="weights file (default the shipped one)")
    q.add_argument("--data", default=None, help="a data set folder to take a rendered frame from")
    q.add_argument("--runs", type=int, default=100)
    q.add_argument("--loc-frames", type=int, default=24,
                   help="rendered frames (30-60 m) for the localisation-error table; 0 skips it (default 24)")
    q.add_argument("--loc-world", default=None, help=f"world for that table (default {DEFAULT_WORLD})")
    options.data_dir(q)
    q.add_argument("--eval-data", default=None,
                   help="a data set folder to report detection mAP / recall on (e.g. a held-out Portland split)")
    q.add_argument("--eval-split", default="val")
    options.bench_out(q, m.TITLE)


def _sil(q, m: ModuleType) -> None:
    _sim_world(q)
    options.planner(q, FLIGHT)
    options.perception(q, FLIGHT)
    q.add_argument("--control-hz", type=int, default=240, help="controller rate (default 240, as `scmp-sim run`)")
    q.add_argument("--no-thread-table", dest="thread_table", action="store_false",
                   help="only the one mission (no CPU-thread table: alone, on one core, two side by side, each under "
                        "the thread policy and the previous setting)")
    q.add_argument("--json", default=None, metavar="FILE", help="also write the mission's figures as JSON")
    options.world_dirs(q)
    options.threads(q)
    options.bench_out(q, m.TITLE)


def _run(q, m: ModuleType) -> None:
    q.add_argument("--repeats", type=int, default=1,
                   help="runs of each code path (and of the command), medians taken (default 1)")
    q.add_argument("--no-previous", dest="previous", action="store_false",
                   help="do not measure the previous code path (cf313ce's rendering and video recording)")
    q.add_argument("--no-command", dest="command", action="store_false",
                   help="do not time the real `scmp-sim run` command")
    q.add_argument("--cold", action="store_true",
                   help="also time a fresh clone's first run (empty numba and mesh caches: the flight loop compiles)")
    q.add_argument("--quick", action="store_true",
                   help=f"tiny settings for tests: {m.QUICK_STEPS} planning steps, no command run")
    options.bench_out(q, m.TITLE)


def _sweep(q, m: ModuleType) -> None:
    q.add_argument("--grid-worlds", type=int, default=60, help="worlds per Table I condition (default 60)")
    q.add_argument("--missions", type=int, default=4, help="full-simulation missions (default 4; 0 skips)")
    q.add_argument("--profile-repeats", type=int, default=3,
                   help="runs of the grid sweep under each profile, paper and paper-code, median taken (default 3; "
                        "0 skips)")
    options.cache_dir(q)
    options.bench_out(q, m.TITLE)


def _mavlink(q, m: ModuleType) -> None:
    q.add_argument("--commands", type=int, default=200, help="command round trips (default 200)")
    q.add_argument("--seconds", type=float, default=5.0, help="telemetry listening time (default 5 s)")
    options.bench_out(q, m.TITLE)


def _stencils(q, m: ModuleType) -> None:
    _sim_world(q)
    options.data_dir(q)
    q.add_argument("--cache-dir", default=None,
                   help="stencil cache root to build into and load from (default a fresh temporary folder; "
                        "must not already hold this world's stencils)")
    full, quick = m.FULL, m.QUICK
    q.add_argument("--cold", type=int, default=None, help=f"cold stencil builds, median taken (default {full.cold})")
    q.add_argument("--loads", type=int, default=None, help=f"loads from the cache, median taken (default {full.loads})")
    q.add_argument("--scenario-loads", type=int, default=None,
                   help=f"scenario loads per risk model, median taken (default {full.scenario})")
    q.add_argument("--pairs", type=int, default=None,
                   help=f"(ground point, camera) pairs for the ray test (default {full.pairs:,}; 0 skips)")
    q.add_argument("--ray-regions", type=int, default=None,
                   help=f"regions the ray pairs come from (default {full.regions})")
    q.add_argument("--no-compile", action="store_true",
                   help="do not measure the numba compile (a child process with an empty numba cache)")
    q.add_argument("--quick", action="store_true",
                   help=f"tiny settings for tests ({quick.cold} cold build, {quick.loads} cache loads, "
                        f"{quick.pairs:,} ray pairs, no compile child)")
    options.bench_out(q, m.TITLE)


#: Each registry entry's options (name -> adds them to its parser, given the bench module).
OPTIONS: dict[str, Callable[[argparse.ArgumentParser, ModuleType], None]] = {
    "planner": _planner, "world": _world, "sim": _sim, "perception": _perception, "sil": _sil, "run": _run,
    "sweep": _sweep, "mavlink": _mavlink, "stencils": _stencils,
}


def register(subparsers) -> None:
    """Add ``bench`` and its subcommands (one per :data:`scmp_sim.bench.BENCHES` entry)."""
    p = subparsers.add_parser("bench", help="timing benchmarks (written to BENCHMARKS.md)",
                              description="Timing benchmarks; each writes its own section of BENCHMARKS.md.")
    sub = p.add_subparsers(dest="bench_command", metavar="BENCHMARK", required=True)
    for name, bench in BENCHES.items():
        m = importlib.import_module(bench.module)
        # a several-line description (bench planner's) keeps its lines as written
        fmt = argparse.RawDescriptionHelpFormatter if "\n" in m.DESCRIPTION else argparse.HelpFormatter
        q = sub.add_parser(name, help=bench.help, description=m.DESCRIPTION, formatter_class=fmt)
        OPTIONS[name](q, m)
        q.set_defaults(func=m.run)
