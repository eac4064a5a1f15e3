"""Named extension points: one :class:`Registry` per axis along which the product is extended.

An axis is a kind of thing a run can be built with: a planner (:data:`planner.online.PLANNERS`),
a grid sensing model (:data:`planner.sensing.SENSING_MODELS`), a risk model and a presence model
(``scmp_sim.world.risk_model``), a perception kind (``scmp_sim.sensing.factory``), a link
(``scmp_sim.assembly``). Each layer owns the registry of the axis whose computation it holds.

An :class:`Entry` is a canonical name, its aliases, a factory, a one-line description (help texts
list them) and its capabilities as data (a frozen dataclass of the axis: "needs camera images",
"draws r_high spheres", ...). Callers ask an entry what it can do instead of comparing its name
with a literal, so a new entry is one factory and one :meth:`Registry.register` call, and every
command, error message and conformance test (tests/test_registries.py) picks it up.

Names are matched without regard to case or surrounding blanks (``scmp``, ``SC-MP`` and ``sc-mp``
are one planner); an unknown name raises the axis's one-line error listing the registry's names
and the nearest one.

Pure Python (difflib); ``planner/`` holds it because it is the lowest layer every other imports.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

C = TypeVar("C")


@dataclass(frozen=True)
class Entry(Generic[C]):
    """One registered extension: ``name`` (canonical spelling), ``factory`` (the axis says what
    it takes and returns), ``description`` (one line, for help texts), ``aliases`` (other accepted
    spellings) and ``capabilities`` (the axis's capability dataclass)."""

    name: str
    factory: Callable[..., Any]
    description: str
    aliases: tuple[str, ...] = ()
    capabilities: C | None = None

    @property
    def spellings(self) -> tuple[str, ...]:
        return (self.name, *self.aliases)

    def __call__(self, *args, **kwargs):
        """An entry is its factory: ``entry(...)`` builds one."""
        return self.factory(*args, **kwargs)

    def label(self) -> str:
        """``name`` with its aliases, as help texts and errors show it: ``SC-MP (scmp)``."""
        return f"{self.name} ({', '.join(self.aliases)})" if self.aliases else self.name


def _key(name: object) -> str:
    return str(name).strip().lower()


class Registry(Generic[C]):
    """The entries of one axis, in registration order. It reads like a dict of canonical names
    to entries (``for name in reg``, ``reg[name]``, ``reg.items()``), with lookups that accept
    any case and the aliases.

    ``axis``: what an entry is, for messages ("planner"); ``error``: the exception class an
    unknown name raises (the layer's one-line error type); ``option``: the command-line option
    that takes the axis, named in messages (``--planner``); ``capabilities``: the axis's
    capability type, which every entry must carry (None: none)."""

    def __init__(self, axis: str, error: type[Exception] = ValueError, option: str | None = None,
                 capabilities: type | None = None) -> None:
        self.axis = axis
        self.error = error
        self.option = option
        self.capability_type = capabilities
        self._entries: dict[str, Entry[C]] = {}
        self._keys: dict[str, str] = {}     # lower-cased spelling -> canonical name

    # ------------------------------------------------------------------ building

    def register(self, name: str, factory: Callable[..., Any], description: str, *, aliases: tuple[str, ...] = (),
                 capabilities: C | None = None) -> Entry[C]:
        """Add an entry; a spelling (name or alias, any case) already taken is a ValueError (a
        programming error, not bad input)."""
        if not str(name).strip() or "," in name:
            raise ValueError(f"{self.axis} name {name!r}: must be non-empty and contain no comma")
        if not description or "\n" in description:
            raise ValueError(f"{self.axis} {name}: the description must be one non-empty line")
        if self.capability_type is not None and not isinstance(capabilities, self.capability_type):
            raise ValueError(f"{self.axis} {name}: capabilities must be a {self.capability_type.__name__}")
        entry = Entry(str(name), factory, description, tuple(aliases), capabilities)
        taken = [s for s in entry.spellings if _key(s) in self._keys]
        if taken:
            raise ValueError(f"{self.axis} {name}: {', '.join(taken)} already registered")
        self._entries[entry.name] = entry
        for s in entry.spellings:
            self._keys[_key(s)] = entry.name
        return entry

    def unregister(self, name: str) -> None:
        entry = self.get(name)
        del self._entries[entry.name]
        for s in entry.spellings:
            self._keys.pop(_key(s), None)

    @contextmanager
    def registered(self, name: str, factory: Callable[..., Any], description: str, **kw) -> Iterator[Entry[C]]:
        """Register an entry for the length of a ``with`` block (tests, plug-ins tried once)."""
        entry = self.register(name, factory, description, **kw)
        try:
            yield entry
        finally:
            self.unregister(entry.name)

    # ------------------------------------------------------------------ looking up

    def find(self, name: object) -> Entry[C] | None:
        """The entry spelt ``name`` (any case, name or alias), or None."""
        canonical = self._keys.get(_key(name))
        return None if canonical is None else self._entries[canonical]

    def get(self, name: object) -> Entry[C]:
        """The entry spelt ``name``, or the axis's one-line error naming the known names (and the
        nearest, when one is close)."""
        entry = self.find(name)
        if entry is None:
            raise self.error(self.unknown_message(name))
        return entry

    def canonical(self, name: object) -> str:
        """The canonical name of ``name`` (``scmp`` -> ``SC-MP``)."""
        return self.get(name).name

    __getitem__ = get

    def create(self, name: object, *args, **kwargs):
        """The entry's factory called with the arguments."""
        return self.get(name).factory(*args, **kwargs)

    def capabilities(self, name: object) -> C:
        return self.get(name).capabilities

    def parse_list(self, text: str) -> tuple[str, ...]:
        """Comma-separated names -> canonical names, in order, each once; a bad one is the
        axis's one-line error, an empty list too."""
        out: list[str] = []
        for part in str(text).split(","):
            if part.strip():
                n = self.canonical(part)
                if n not in out:
                    out.append(n)
        if not out:
            raise self.error(f"{self.option or self.axis}: no {self.axis} given; choose from {self.names_text()}")
        return tuple(out)

    def unknown_message(self, name: object) -> str:
        """``[--option: ]unknown <axis> 'name'; choose from <names>[; did you mean X?]``."""
        where = f"{self.option}: " if self.option else ""
        return f"{where}unknown {self.axis} {str(name)!r}; choose from {self.names_text()}{self.hint(name)}"

    def nearest(self, name: object) -> str | None:
        """The canonical name whose spelling is closest to ``name`` (difflib ratio >= 0.6), or None."""
        spellings = [s for e in self.entries() for s in e.spellings]
        near = difflib.get_close_matches(_key(name), [_key(s) for s in spellings], n=1, cutoff=0.6)
        return self._entries[self._keys[near[0]]].name if near else None

    def hint(self, name: object) -> str:
        """``; did you mean X?`` for a near miss, else empty."""
        best = self.nearest(name)
        return f"; did you mean {best}?" if best else ""

    # ------------------------------------------------------------------ listing

    @property
    def names(self) -> tuple[str, ...]:
        """Canonical names in registration order."""
        return tuple(self._entries)

    def names_text(self) -> str:
        """``SC-MP (scmp), PP, SC, ...``: every name with its aliases, for messages and help."""
        return ", ".join(e.label() for e in self.entries())

    def help_text(self) -> str:
        """Each entry as ``name (aliases): description``, separated by '; ' (argparse help)."""
        return "; ".join(f"{e.label()}: {e.description}" for e in self.entries())

    def entries(self) -> list[Entry[C]]:
        """The entries in registration order."""
        return list(self._entries.values())

    def items(self) -> list[tuple[str, Entry[C]]]:
        """(canonical name, entry) pairs, as a dict's items (an entry is callable: its factory)."""
        return list(self._entries.items())

    def __iter__(self) -> Iterator[str]:
        """The canonical names, as iterating a dict gives its keys."""
        return iter(list(self._entries))

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, name: object) -> bool:
        return self.find(name) is not None

    def __repr__(self) -> str:
        return f"Registry({self.axis!r}: {', '.join(self._entries)})"
