"""The ``scmp-sim`` command line: ``run``, ``plan``, ``experiment``, ``bench``, ``world``, ``perception``.

Each subcommand lives in its own module exposing ``register(subparsers)``, which adds its parser
and sets ``func(args) -> int``. Bad input anywhere surfaces as one line on stderr and exit code 2,
never a traceback.
"""

from __future__ import annotations

import argparse
import sys

from planner.model import PlannerInputError

from .world.city import WorldDataError


class UserError(Exception):
    """A problem with what the user asked for (bad file, bad option); printed as one line."""


def build_parser() -> argparse.ArgumentParser:
    from . import bench, experiments, perception_cmd, plan_cmd, run_cmd, world_cmd

    p = argparse.ArgumentParser(prog="scmp-sim", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    run_cmd.register(sub)
    plan_cmd.register(sub)
    experiments.register(sub)
    bench.register(sub)
    world_cmd.register(sub)
    perception_cmd.register(sub)
    from . import sitl_cmd  # MAVLink SITL endpoint (scmp_sim/mavlink)
    sitl_cmd.register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UserError, PlannerInputError, WorldDataError) as e:
        print(f"scmp-sim: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("scmp-sim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # run as scmp_sim.cli, so UserError is the same class everywhere
    from scmp_sim.cli import main as _main

    sys.exit(_main())
