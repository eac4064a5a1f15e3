"""Options that several commands take, declared once (names, defaults and help texts).

Each function adds one option to an argparse parser; the commands' modules call them instead of
spelling the option out. Imports: the standard library and :mod:`scmp_sim.resources`.
"""

from __future__ import annotations

from scmp_sim.resources import CACHE_DIR_ENV, DATA_DIR_ENV


def data_dir(p, prefix: str = "") -> None:
    """``--data-dir DIR``: the data directory that real-city world files name their files in."""
    p.add_argument("--data-dir", default=None,
                   help=f"{prefix}data directory for real-city worlds (default ${DATA_DIR_ENV})")


def cache_dir(p, prefix: str = "") -> None:
    """``--cache-dir DIR``: the mesh cache."""
    p.add_argument("--cache-dir", default=None,
                   help=f"{prefix}mesh cache (default ${CACHE_DIR_ENV} or ~/.cache/scmp-sim)")


def world_dirs(p, prefix: str = "") -> None:
    """``--data-dir`` and ``--cache-dir``."""
    data_dir(p, prefix)
    cache_dir(p, prefix)


def no_progress(p) -> None:
    """``--no-progress``: no progress bar on stderr."""
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def bench_out(p, title: str) -> None:
    """``--out FILE``: the markdown file whose section a benchmark (re)writes."""
    p.add_argument("--out", default="BENCHMARKS.md",
                   help=f"markdown file whose '## {title}' section is (re)written; '-' for none "
                        "(default BENCHMARKS.md)")


def world_arg(p, default_text: str = "an embedded synthetic city", dest: str = "world") -> None:
    """The optional positional WORLD: a name under worlds/ or a world file."""
    p.add_argument(dest, nargs="?", metavar="WORLD",
                   help=f"a world name under worlds/ or a world file; default (or 'default'): {default_text}")


def risk_model(p, default_text: str = "the world file's [risk] model, else sphere") -> None:
    """``--risk-model sphere|camera``: the risk model the planner plans against."""
    p.add_argument("--risk-model", choices=("sphere", "camera"), default=None,
                   help="privacy risk model: 'sphere' (the paper's eq 1) or 'camera' (what the gimbal camera "
                        f"resolves of each private area, DORI levels); default: {default_text}")
