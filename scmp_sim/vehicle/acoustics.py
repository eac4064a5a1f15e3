"""The drone's sound source and the noise limits: ``assets/m100/params.toml [noise]``, typed.

What residents hear of the UAV at their yard is priced by the noise model
(:mod:`scmp_sim.world.noise`); its constants live in params.toml's ``[noise]`` table with their
sources (which are caps, rules, physics or assumptions is said there). This module is that
table's one parser: it is read through :func:`scmp_sim.vehicle.camera_modes.read_params` (the one
reader of params.toml), checked against :data:`NOISE` (an unknown key, a wrong type: one line
naming the file, the key and the nearest one), and every value against its physical rule
(:func:`noise_problem`: ``[noise] limit_day_dba = -3 breaks the rule: ...``).

``time_of_day`` (a world's ``[mission] time_of_day``, ``--time-of-day``) picks the limit:
:data:`TIMES_OF_DAY`.

Imports: the standard library, :mod:`scmp_sim.errors`, :mod:`scmp_sim.resources`,
:mod:`scmp_sim.schema`, :mod:`.camera_modes` (the reader and the rule's wording).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import lru_cache
from pathlib import Path

from scmp_sim.errors import UserError
from scmp_sim.resources import M100_PARAMS
from scmp_sim.schema import NUMBER, Table, check

from .camera_modes import broken_rule, read_params


class NoiseParamError(UserError):
    """A bad ``[noise]`` table or time of day (one line)."""


#: The times of day a mission may be flown at, each picking its limit (Portland City Code
#: 18.10.010: day 7 am to 10 pm, night 10 pm to 7 am).
TIMES_OF_DAY = ("day", "night")
DEFAULT_TIME_OF_DAY = "day"


@dataclass(frozen=True)
class NoiseParams:
    """The noise model's constants (params.toml ``[noise]``; its comments give each one's source).

    source_lwa_db: the drone's A-weighted sound power L_WA (dB re 1 pW; a cap, EU 2019/945 class
    C2); spherical_loss_db: 10 lg(4 pi) = 11 dB of free-field spreading; ground_reflection_db: dB
    added for the ground (0: none, 3: a hard ground); tonal_penalty_db: dB the limit is lowered by
    for tonal sound; limit_day_dba / limit_night_dba: the limits at a residential property line
    (dBA); receiver_height_m: the listener's ear height (m); min_distance_m: the slant distance's
    floor (m); sight_radius_m: horizontal distance to a yard (m) within which the drone counts as
    in sight; sight_full_m / sight_zero_m: heights (m) of full and of no sight weight (linear in
    between); sight_weight: the sight term's weight against the noise term (per second);
    weight: the noise cost's weight in the planner's objective (``--noise-weight``)."""

    source_lwa_db: float = 92.1
    spherical_loss_db: float = 11.0
    ground_reflection_db: float = 0.0
    tonal_penalty_db: float = 5.0
    limit_day_dba: float = 55.0
    limit_night_dba: float = 50.0
    receiver_height_m: float = 1.5
    min_distance_m: float = 1.0
    sight_radius_m: float = 30.0
    sight_full_m: float = 25.0
    sight_zero_m: float = 75.0
    sight_weight: float = 0.25
    weight: float = 1.0

    def limit_dba(self, time_of_day: str) -> float:
        """The code's limit (dBA) at ``time_of_day`` (one of :data:`TIMES_OF_DAY`)."""
        tod = check_time_of_day(time_of_day, "time_of_day")
        return self.limit_day_dba if tod == "day" else self.limit_night_dba

    def rated_limit_dba(self, time_of_day: str) -> float:
        """The limit the unweighted level is compared with: the code's less the tonal penalty."""
        return self.limit_dba(time_of_day) - self.tonal_penalty_db

    def free_distance_m(self, time_of_day: str) -> float:
        """The slant distance (m) beyond which the level is at or below the rated limit."""
        return 10 ** ((self.source_lwa_db - self.spherical_loss_db + self.ground_reflection_db
                       - self.rated_limit_dba(time_of_day)) / 20.0)


#: ``[noise]``: every field of :class:`NoiseParams`, a number.
NOISE = Table({f.name: NUMBER for f in fields(NoiseParams)})


def check_time_of_day(value: object, where: str) -> str:
    """``value`` as one of :data:`TIMES_OF_DAY` (any case), or a one-line error naming ``where``."""
    v = str(value).strip().lower()
    if v not in TIMES_OF_DAY:
        raise NoiseParamError(f"{where} {value!r} is not one of {', '.join(TIMES_OF_DAY)}")
    return v


def noise_problem(p: NoiseParams) -> str | None:
    """The first physically meaningless value of ``p`` as one line naming it and the rule, or None.
    Rules: distances, heights and the source level positive (a sound power of 0 dB re 1 pW or less
    is no drone); losses, penalties and weights >= 0; limits above 0 dBA and the night's at most
    the day's; the sight weight's heights ordered (full below zero)."""
    positive = (("source_lwa_db", "dB"), ("min_distance_m", "m"), ("limit_day_dba", "dBA"),
                ("limit_night_dba", "dBA"), ("sight_zero_m", "m"))
    for key, unit in positive:
        v = getattr(p, key)
        if not v > 0:
            return broken_rule("noise", key, v, f"must be > 0 {unit}")
    for key in ("spherical_loss_db", "tonal_penalty_db", "receiver_height_m", "sight_radius_m", "sight_full_m",
                "sight_weight", "weight"):
        v = getattr(p, key)
        if not v >= 0:
            return broken_rule("noise", key, v, "must be >= 0")
    if not -10.0 <= p.ground_reflection_db <= 6.0:
        return broken_rule("noise", "ground_reflection_db", p.ground_reflection_db,
                           "a ground term lies within -10..+6 dB (a hard ground adds 3)")
    if p.limit_night_dba > p.limit_day_dba:
        return broken_rule("noise", "limit_night_dba", p.limit_night_dba,
                           f"must be <= limit_day_dba ({p.limit_day_dba:g} dBA): nights are not louder")
    if not p.sight_full_m < p.sight_zero_m:
        return broken_rule("noise", "sight_full_m", p.sight_full_m,
                           f"must be below sight_zero_m ({p.sight_zero_m:g} m)")
    return None


def noise_params_from(table: dict, where: str, base: NoiseParams | None = None) -> NoiseParams:
    """``base`` (default :class:`NoiseParams`' defaults) with a ``[noise]``-like ``table`` over it,
    schema-checked and rule-checked; a bad value is a one-line :class:`NoiseParamError` that
    starts with ``where``."""
    check(table, NOISE, where="noise", file=where, error=NoiseParamError)
    p = NoiseParams(**{**(base or NoiseParams()).__dict__, **{k: float(v) for k, v in table.items()}})
    problem = noise_problem(p)
    if problem:
        raise NoiseParamError(f"{where}: {problem}")
    return p


def load_noise(path: str | Path = M100_PARAMS) -> NoiseParams:
    """``[noise]`` of params.toml (defaults where it is absent); a bad table is one line."""
    return _load_noise(str(Path(path).resolve()))


@lru_cache(maxsize=8)
def _load_noise(path: str) -> NoiseParams:
    table = read_params(path, NoiseParamError).get("noise", {})
    if not isinstance(table, dict):
        raise NoiseParamError(f"{path}: [noise] must be a table")
    return noise_params_from(table, path)

