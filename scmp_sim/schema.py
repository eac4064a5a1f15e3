"""Declared shapes of the TOML documents the project reads, and the one checker for them.

Every TOML file (world files, grid files, the airframe's ``params.toml``) and every table parsed
from one (``[camera]``, ``[risk_classes.*]``, ``[source.mapping]``, ``[source.fields]``,
``[camera_modes]``) is checked against a :class:`Table` before its values are used, so that a typo
is a one-line error instead of a silently different world::

    source: unknown key 'obstacle_densty' for kind 'random' (known: kind, obstacle_density,
        private_density, seed); did you mean obstacle_density?
    unknown table [mision] (known: camera, description, frame, grid, ...); did you mean [mission]?
    mission.t_b must be a finite number, got 'soon'

(each on one line, prefixed with the file when the caller names it). A schema states names and
types only; ranges and cross-field rules (``shape`` has three entries, ``ws`` in (0, 1]) stay
with the code that reads the values, which already says what is wrong in its own words.

Building blocks:

- :class:`Value`: a leaf type with the phrase an error uses (``STRING``, ``INTEGER``, ``NUMBER``
  = finite int or float, ``ANY_NUMBER`` = also nan/inf, ``BOOLEAN``), :func:`array_of`,
  :func:`one_of`;
- :class:`Table`: declared ``keys`` (each a Value, a Table or a :class:`TableArray`), optional
  ``values`` for free-form tables (any name, each value of that type: ``[risk_classes]``,
  ``values = {R1 = "dense"}``), ``required`` names;
- :func:`read_toml`: a file's document, or one line naming the file when it cannot be read or
  parsed;
- :func:`variants`: tables whose shape depends on one value (a world file's ``source.kind``):
  a name of another variant is reported with the variant it belongs to.

:func:`check` raises the caller's error class (a :class:`~scmp_sim.errors.UserError`, or a domain
error such as ``WorldDataError`` or ``GridFileError``), :class:`SchemaError` by default.

Imports: the standard library (tomli on Python 3.10) and :mod:`scmp_sim.errors`.
"""

from __future__ import annotations

import difflib
import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Union

from scmp_sim.errors import UserError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["ANY_NUMBER", "BOOLEAN", "INTEGER", "NUMBER", "STRING", "SchemaError", "Table", "TableArray", "Value",
           "array_of", "check", "nearest", "one_of", "variants"]


class SchemaError(UserError):
    """A document that does not match its schema: unknown key or table, wrong type (one line)."""


@dataclass(frozen=True)
class Value:
    """A leaf type: ``test(v)`` says whether ``v`` is one; ``name`` ('a finite number') and
    ``plural`` ('finite numbers') are how an error names it."""

    name: str
    test: Callable[[Any], bool]
    plural: str = ""


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


STRING = Value("a string", lambda v: isinstance(v, str), "strings")
INTEGER = Value("an integer", _is_int, "integers")
#: An int or a finite float (TOML's nan and inf are not numbers a file means).
NUMBER = Value("a finite number", lambda v: _is_num(v) and math.isfinite(v), "finite numbers")
#: Any int or float, nan and inf included: for values whose reader names the valid range itself.
ANY_NUMBER = Value("a number", _is_num, "numbers")
BOOLEAN = Value("true or false", lambda v: isinstance(v, bool), "booleans")


def array_of(item: Value, name: str | None = None, length: int | None = None) -> Value:
    """A TOML array whose every entry is an ``item`` (empty arrays pass), of ``length`` entries
    when given."""
    plural = item.plural or "values"
    what = f"{length} {plural}" if length is not None else plural
    return Value(name or f"an array of {what}",
                 lambda v: (isinstance(v, list) and (length is None or len(v) == length)
                            and all(item.test(x) for x in v)),
                 f"arrays of {what}")


def one_of(*types: Value) -> Value:
    """Any of ``types`` ('a string or an array of strings')."""
    return Value(" or ".join(t.name for t in types), lambda v: any(t.test(v) for t in types),
                 " or ".join(t.plural or t.name for t in types))


@dataclass(frozen=True)
class TableArray:
    """An array of tables (``[[source.boxes]]``), each checked against ``table``."""

    table: Table
    name: str = "an array of tables"


Spec = Union[Value, "Table", TableArray]


@dataclass(frozen=True)
class Table:
    """A TOML table: ``keys`` name -> spec; ``values``: the spec of every other name (a free-form
    table), None for none; ``required``: names that must be present; ``context`` and
    ``elsewhere``: set by :func:`variants`."""

    keys: Mapping[str, Spec] = field(default_factory=dict)
    values: Spec | None = None
    required: tuple[str, ...] = ()
    #: e.g. "for kind 'random'", appended to the table's unknown-name errors.
    context: str = ""
    #: names of other variants -> where they belong ('kind osm, geojson').
    elsewhere: Mapping[str, str] = field(default_factory=dict)
    name: str = "a table"


def variants(by: Mapping[str, Table], label: str) -> dict[str, Table]:
    """One table per value of a discriminator (``label``, e.g. 'kind'): each variant's errors say
    "for kind 'random'" and name the variant a name of another variant belongs to."""
    out = {}
    for v, t in by.items():
        others: dict[str, list[str]] = {}
        for w, u in by.items():
            if w != v:
                for k in u.keys:
                    if k not in t.keys:
                        others.setdefault(k, []).append(w)
        out[v] = replace(t, context=f"for {label} {v!r}",
                         elsewhere={k: f"{label} {', '.join(ws)}" for k, ws in others.items()})
    return out


def nearest(name: str, known, cutoff: float = 0.6) -> str | None:
    """The known name closest to ``name`` (difflib ratio >= ``cutoff``; case-insensitive), or None."""
    low = {str(k).lower(): str(k) for k in known}
    hit = difflib.get_close_matches(str(name).lower(), list(low), n=1, cutoff=cutoff)
    return low[hit[0]] if hit else None


def read_toml(path, error: type[Exception] = None) -> dict:
    """A TOML file's document; ``error`` (default :class:`SchemaError`) with one line naming the
    file if it cannot be read or is not TOML (the parser's first line says where)."""
    err = error or SchemaError
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise err(f"{path}: cannot read: {e}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise err(f"{path}: not valid TOML: {str(e).splitlines()[0]}") from None


def check(doc: Any, schema: Table, *, where: str = "", file: str | None = None,
          error: type[Exception] = SchemaError) -> None:
    """Raise ``error`` (one line) at the first entry of ``doc`` that ``schema`` does not allow.

    where: the dotted path of ``doc`` in its file ('' for the whole file, 'source.fields');
    file: prefixed to the message as ``'<file>: '`` when given. Unknown names in a table are
    reported before its values are looked at, in document order."""
    try:
        _check(doc, schema, where)
    except _Mismatch as e:
        raise error(f"{file}: {e.msg}" if file else e.msg) from None


class _Mismatch(Exception):
    def __init__(self, msg: str) -> None:
        super().__init__(msg)
        self.msg = msg


def _child(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _show(v: Any) -> str:
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
        return "an array of tables"
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


def _is_table_like(v: Any) -> bool:
    return isinstance(v, dict) or (isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v))


def _unknown(where: str, t: Table, key: str, value: Any) -> str:
    known = sorted(t.keys)
    ctx = f" {t.context}" if t.context else ""
    listed = ", ".join(known) if known else "none"
    if key in t.elsewhere:
        hint = f"; {f'[{_child(where, key)}]' if _is_table_like(value) else key} is for {t.elsewhere[key]}"
    else:
        best = nearest(key, known)
        hint = ""
        if best is not None:
            spec = t.keys[best]
            hint = f"; did you mean [{_child(where, best)}]?" if isinstance(spec, (Table, TableArray)) \
                else f"; did you mean {best}?"
    if _is_table_like(value):
        inside = f" in [{where}]" if where else ""
        return f"unknown table [{_child(where, key)}]{ctx} (known{inside}: {listed}){hint}"
    return f"{where + ': ' if where else ''}unknown key {key!r}{ctx} (known: {listed}){hint}"


def _check(v: Any, spec: Spec, where: str, free_key: bool = False) -> None:
    if isinstance(spec, Table):
        if not isinstance(v, dict):
            raise _Mismatch(f"{where or 'the document'} must be a table, got {_show(v)}")
        for k, x in v.items():
            if k not in spec.keys and spec.values is None:
                raise _Mismatch(_unknown(where, spec, k, x))
        for k in spec.required:
            if k not in v:
                need = ", ".join(spec.required)
                raise _Mismatch(f"missing table [{_child(where, k)}]" if isinstance(spec.keys.get(k), Table)
                                else f"{where + ': ' if where else ''}missing key {k!r} (required: {need})")
        for k, x in v.items():
            sub = spec.keys.get(k)
            _check(x, sub if sub is not None else spec.values, _child(where, k), free_key=sub is None)
    elif isinstance(spec, TableArray):
        if not (isinstance(v, list) and all(isinstance(x, dict) for x in v)):
            raise _Mismatch(f"{where} must be {spec.name} ([[{where}]]), got {_show(v)}")
        for i, x in enumerate(v):
            _check(x, spec.table, f"{where}[{i}]")
    elif not spec.test(v):
        msg = f"{where} must be {spec.name}, got {_show(v)}"
        if free_key and isinstance(v, dict):
            last = where.rpartition(".")[2]
            sub = next(iter(v), "x")
            msg += f' (a key with a dot in it must be quoted: "{last}.{sub}" = ...)'
        raise _Mismatch(msg)
