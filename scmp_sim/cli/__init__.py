"""The ``scmp-sim`` command line: ``run``, ``plan``, ``experiment``, ``bench``, ``world``,
``perception``, ``sitl``.

Each subcommand lives in its own module of this package exposing ``register(subparsers)``, which
adds its parser and sets ``func(args) -> int``; options several commands share are declared once
in :mod:`scmp_sim.cli.options`. The modules here are the argparse faces only: they check options,
call the library (``scmp_sim.assembly`` builds a run) and print. Nothing outside this package
imports it. Bad input anywhere surfaces as one line on stderr and exit code 2, never a
traceback: every such error derives from :class:`scmp_sim.errors.UserError` (or is the planner's
``PlannerInputError``), caught here as one tuple.
"""

from __future__ import annotations

import argparse
import sys

from scmp_sim.cli import bench, experiment, perception, plan, run, sitl, world
from scmp_sim import threads
from scmp_sim.errors import USER_ERRORS, UserError

__all__ = ["UserError", "build_parser", "main"]


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors (a missing argument, an invalid choice, ``--runs abc``) are one line
    on stderr, ``scmp-sim run: error: <what>; see scmp-sim run --help``, exit code 2, as every
    other bad input (argparse's own prints the usage first)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}; see {self.prog} --help\n")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="scmp-sim", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in (run, plan, experiment, bench, world, perception, sitl):
        command.register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if getattr(args, "thread_policy", False):
            if args.threads is not None and args.threads < 1:
                raise UserError(f"--threads must be >= 1, got {args.threads}")
            threads.apply(args.threads)
        return int(args.func(args) or 0)
    except USER_ERRORS as e:
        print(f"scmp-sim: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("scmp-sim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
