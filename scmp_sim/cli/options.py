"""Options that several commands take, declared once (names, defaults and help texts).

Each function adds one option to an argparse parser; the commands' modules call them instead of
spelling the option out. The extension axes' options (``--planner(s)``, ``--perception``,
``--link``, ``--risk-model``, ``--sensing``) take their names, aliases and descriptions from the axis's registry
and their defaults from a command family of :mod:`scmp_sim.command_defaults`; the value is
checked where it is used (the registry's one-line error), not by argparse, so that every
spelling the registry accepts (any case, aliases) is accepted.

Imports: the standard library, :mod:`scmp_sim.resources`, :mod:`scmp_sim.command_defaults` and
the light registries (:mod:`planner.online`, :mod:`scmp_sim.sensing.factory`,
:mod:`scmp_sim.links`, :mod:`scmp_sim.world.risk_model`).
"""

from __future__ import annotations

from planner.online import PLANNERS
from planner.sensing import SENSING_MODELS

from scmp_sim.command_defaults import AxisDefaults
from scmp_sim.links import LINKS
from scmp_sim.resources import CACHE_DIR_ENV, DATA_DIR_ENV
from scmp_sim.sensing.factory import PERCEPTIONS
from scmp_sim.vehicle.acoustics import TIMES_OF_DAY
from scmp_sim.world.noise import NOISE_MODELS
from scmp_sim.world.risk_model import DEFAULT_RISK_MODEL, RISK_MODELS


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


def threads(p) -> None:
    """``--threads N``: the CPU cores the command's process uses; numba's, torch's and BLAS's
    thread pools are sized together to it (:mod:`scmp_sim.threads`), so they never
    oversubscribe the cores. ``scmp_sim.cli.main`` applies it before the command runs."""
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help="CPU cores to use: numba, torch and BLAS thread pools sized together (default: all "
                        "this process may use, e.g. under taskset)")
    p.set_defaults(thread_policy=True)


def world_arg(p, default_text: str = "an embedded synthetic city", dest: str = "world") -> None:
    """The optional positional WORLD: a name under worlds/ or a world file."""
    p.add_argument(dest, nargs="?", metavar="WORLD",
                   help=f"a world name under worlds/ or a world file; default (or 'default'): {default_text}")


def risk_model(p, family: AxisDefaults | None = None, default_text: str | None = None) -> None:
    """``--risk-model NAME``: the risk model the planner plans against (:data:`RISK_MODELS`);
    default ``family.risk_model`` (None: the world file's [risk] model)."""
    default = family.risk_model if family is not None else None
    text = default_text or (default if default else f"the world file's [risk] model, else {DEFAULT_RISK_MODEL}")
    p.add_argument("--risk-model", default=default, metavar="NAME",
                   help=f"privacy risk model: {RISK_MODELS.help_text()}; default: {text}")


def noise(p, family: AxisDefaults | None = None) -> None:
    """``--noise-model NAME`` (:data:`scmp_sim.world.noise.NOISE_MODELS`; default
    ``family.noise_model``, None: the risk model's), ``--noise-weight W`` (the noise cost's
    weight in the objective, >= 0; default params.toml [noise] weight) and ``--time-of-day
    day|night`` (the limit; default the world's [mission] time_of_day, else day). Checked where
    they are used (the registry's and the world's one-line errors)."""
    default = family.noise_model if family is not None else None
    text = default or "spherical where the risk model is camera, none under sphere"
    p.add_argument("--noise-model", default=default, metavar="NAME",
                   help=f"what the drone's presence at a yard costs: {NOISE_MODELS.help_text()}; default: {text}")
    p.add_argument("--noise-weight", type=float, default=None, metavar="W",
                   help="weight of the noise cost in the objective J = risk + W * noise (>= 0; default "
                        "assets/m100/params.toml [noise] weight)")
    p.add_argument("--time-of-day", default=None, metavar="|".join(TIMES_OF_DAY),
                   help="picks the noise limit (Portland: 55 dBA by day, 50 at night); default the world's "
                        "[mission] time_of_day, else day")


def noise_kwargs(args) -> dict:
    """The noise settings of parsed ``args`` as :func:`scmp_sim.world.defaults.load_world` takes them."""
    return {"noise_model": getattr(args, "noise_model", None), "noise_weight": getattr(args, "noise_weight", None),
            "time_of_day": getattr(args, "time_of_day", None)}
def sensing(p, family: AxisDefaults | None = None, default_text: str | None = None) -> None:
    """``--sensing NAME``: the grid sensing model the mission senses with
    (:data:`planner.sensing.SENSING_MODELS`, any case or an alias); default ``family.sensing``
    (None: the world file's [mission] sensing, else its risk model's)."""
    default = family.sensing if family is not None else None
    text = default_text or (default if default else
                            "the world file's [mission] sensing, else its risk model's (sphere: radius, camera: camera)")
    p.add_argument("--sensing", default=default, metavar="NAME",
                   help=f"grid sensing model: {SENSING_MODELS.help_text()}; default: {text}")


def planner(p, family: AxisDefaults, extra: str = "") -> None:
    """``--planner NAME``: one planner of :data:`planner.online.PLANNERS` (any case, or an alias)."""
    p.add_argument("--planner", default=family.planner, metavar="NAME",
                   help=f"planner{extra}: {PLANNERS.help_text()} (default {family.planner})")


def planners(p, family: AxisDefaults, extra: str = "") -> None:
    """``--planners A,B,...``: comma-separated planners (names or aliases, any case)."""
    default = ",".join(family.planners)
    p.add_argument("--planners", default=None, metavar="A,B,...",
                   help=f"comma-separated planners{extra}, of {PLANNERS.names_text()} (default {default})")


def perception(p, family: AxisDefaults) -> None:
    """``--perception KIND``: a perception kind of :data:`scmp_sim.sensing.factory.PERCEPTIONS`."""
    p.add_argument("--perception", default=family.perception, metavar="KIND",
                   help=f"perception: {PERCEPTIONS.help_text()} (default {family.perception})")


def link(p, family: AxisDefaults) -> None:
    """``--link NAME``: how the mission reaches its aircraft (:data:`scmp_sim.links.LINKS`)."""
    p.add_argument("--link", default=family.link, metavar="NAME",
                   help=f"{LINKS.help_text()} (default {family.link}); the same mission code on every link")


def connect_timeout(p) -> None:
    """``--connect-timeout S``: how long a MAVLink link waits for the vehicle's first heartbeat."""
    p.add_argument("--connect-timeout", type=float, default=None, metavar="S",
                   help="--link mavlink: seconds to wait for the vehicle's first heartbeat before giving up "
                        "(default 15)")
