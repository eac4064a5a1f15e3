"""Evaluation profiles: named sets of ``planner.choices`` read from ``scmp_sim/data/profiles.toml``.

``paper`` is the paper as it states its set-up (every default of :class:`planner.choices.Choices`);
``paper-code`` the choices of the authors' public code, each with its source in the file. A
profile names only the choices it changes; ``--set name=value,...`` changes more on top.

Imports: :mod:`planner.choices`, :mod:`scmp_sim.errors`, :mod:`scmp_sim.resources`, :mod:`scmp_sim.schema`.
"""

from __future__ import annotations

from pathlib import Path

from planner.choices import Choices, format_value, parse_settings
from planner.model import PlannerInputError
from scmp_sim.errors import UserError
from scmp_sim.resources import PROFILES
from scmp_sim.schema import read_toml

#: The profile the experiments run unless --profile says otherwise.
DEFAULT_PROFILE = "paper"


def load_profiles(path: Path = PROFILES) -> dict[str, Choices]:
    """Every profile of the file as Choices (a one-line UserError names a bad table or value)."""
    data = read_toml(path, UserError)
    out = {}
    for name, table in data.items():
        if not isinstance(table, dict):
            raise UserError(f"profiles file {path}: {name!r} must be a table [{name}]")
        try:
            out[name] = Choices().with_settings({k: v for k, v in table.items()})
        except PlannerInputError as e:
            raise UserError(f"profiles file {path}, profile {name!r}: {e}") from None
    return out


def resolve(profile: str | None, settings: str | None = None,
            profiles: dict[str, Choices] | None = None) -> Choices:
    """The choices of ``profile`` (default paper) with ``--set`` text applied on top;
    ``profiles``: :func:`load_profiles`' (read here when not given)."""
    profiles = profiles if profiles is not None else load_profiles()
    name = profile or DEFAULT_PROFILE
    if name not in profiles:
        raise UserError(f"--profile: unknown profile {name!r}; choose from {', '.join(profiles)}")
    choices = profiles[name]
    if settings:
        try:
            choices = choices.with_settings(parse_settings(settings))
        except PlannerInputError as e:
            raise UserError(f"--set: {e}") from None
    return choices


def label(profile: str | None, choices: Choices, profiles: dict[str, Choices] | None = None) -> str:
    """How a run is named in tables: the profile, plus what --set changed on it."""
    name = profile or DEFAULT_PROFILE
    base = (profiles if profiles is not None else load_profiles())[name]
    extra = {k: v for k, v in choices.changed().items() if base.changed().get(k) != v}
    extra.update({k: format_value(getattr(choices, k)) for k in base.changed() if k not in choices.changed()})
    return name + ("" if not extra else " + " + ",".join(f"{k}={v}" for k, v in sorted(extra.items())))
