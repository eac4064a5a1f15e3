"""The timing benchmarks (``scmp-sim bench NAME``), each writing its own section of BENCHMARKS.md.

:data:`BENCHES` is the one registry: every benchmark's name, the module that runs it (exposing
``run(args) -> int`` and its constants: ``SECTION``, ``TITLE``, ``DESCRIPTION``, goals) and its
one-line help. ``scmp_sim.cli.bench`` builds the ``bench`` subcommands from it; the modules
write their sections through :mod:`scmp_sim.bench.report`. See README.md in this folder.

Imports: the standard library only (the bench modules are imported by whoever runs one).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Bench:
    """One benchmark: ``module`` (dotted path; its ``run(args)`` runs it) and ``help`` (the
    one-line summary ``scmp-sim bench --help`` lists)."""

    module: str
    help: str


#: name -> Bench, in the order ``scmp-sim bench --help`` lists them.
BENCHES: dict[str, Bench] = {
    "planner": Bench("scmp_sim.bench.planner",
                     "exact (8) solve, SC-MP step, heap baseline, episode throughput"),
    "world": Bench("scmp_sim.bench.world", "import + discretise + mesh time of a world, cold and cached"),
    "sim": Bench("scmp_sim.bench.sim", "simulator real-time factor and camera frame times"),
    "perception": Bench("scmp_sim.bench.perception", "detector inference time (1 thread) and localisation time"),
    "sil": Bench("scmp_sim.bench.sil",
                 "real-time factor of a full SIL mission (physics + camera + YOLO + planner)"),
    "run": Bench("scmp_sim.bench.run",
                 "wall time and start-up of the main job (scmp-sim run), beside the previous code path"),
    "sweep": Bench("scmp_sim.bench.sweep", "experiment sweep throughput, local vs Dask (episodes/min, per core)"),
    "mavlink": Bench("scmp_sim.bench.mavlink",
                     "MAVLink command round-trip latency and telemetry rates over loopback"),
    "stencils": Bench("scmp_sim.bench.stencils",
                      "camera risk model: stencil build (cold, cached), planner on its stencils, ray test"),
}
