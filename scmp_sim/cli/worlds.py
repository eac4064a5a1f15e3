"""How a command loads its world: :func:`load_world`, used by every command that takes WORLD
(``run``, ``plan``, ``sitl``, ``experiment``, ``world info|map|build``), so that each prints the
same warnings the same way.

A world's import warnings (a skipped Point or LineString feature, features whose class value the
mapping lacks, buildings without a usable height: ``Scenario.warnings``) go to stderr, one line
each, ``scmp-sim: warning: <warning>``, before the command does anything else: a world is never
accepted without a word about what of it was left out. The commands that describe a world
(``world info|map|build``) load it with ``check_endpoints=False``, so that a start or goal that is
not free to fly is reported (one warning line each, with its cause and the nearest free cell)
instead of stopping the description; every other command refuses such a world with that line
as its error.

Imports: :mod:`scmp_sim.world.defaults` and :mod:`scmp_sim.world.scenario` (light).
"""

from __future__ import annotations

import sys

from scmp_sim.world.defaults import load_world as _load_world
from scmp_sim.world.scenario import Scenario

#: What starts a warning line on stderr (an error line starts ``scmp-sim: error:``).
WARNING = "scmp-sim: warning:"


def warn(message: str) -> None:
    """One warning line on stderr."""
    print(f"{WARNING} {message}", file=sys.stderr, flush=True)


def print_world_warnings(sc: Scenario) -> None:
    """``sc``'s import warnings and its blocked endpoints (start or goal not free; only a world
    loaded with ``check_endpoints=False`` has them), one line each on stderr."""
    for w in sc.warnings:
        warn(w)
    for b in sc.blocked_endpoints:
        warn(f"{sc.source}: the mission cannot fly: {b.message(f'grid.{b.what}')}")


def load_world(world: str | None, data_dir: str | None = None, seed: int = 0, *, flight: bool = True,
               risk_model: str | None = None, check_endpoints: bool = True, sensing: str | None = None,
               **noise) -> Scenario:
    """:func:`scmp_sim.world.defaults.load_world` (same arguments), then its warnings on stderr
    (:func:`print_world_warnings`)."""
    sc = _load_world(world, data_dir, seed, flight=flight, risk_model=risk_model, check_endpoints=check_endpoints,
                     sensing=sensing, **noise)
    print_world_warnings(sc)
    return sc
