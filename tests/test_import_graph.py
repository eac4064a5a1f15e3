"""The house's layering, checked from the source: no import cycles anywhere, nothing outside the
command line imports it, one place assembles a run, and every module of ``scmp_sim`` imports only
what the "may import" column of the package table in scmp_sim/README.md allows its row.

The graph is read with ``ast`` (no module is imported): an edge A -> B for every ``import`` or
``from ... import`` in A that names B or a name inside B, at module level or inside a function
(an import inside a function still ties the two modules together), and under
``if TYPE_CHECKING:`` as well: a type-only import is still a dependency of the one module on the
other (a reader, a type checker and the layering see it), so no cycle may run through one either.

The table's format (its keywords, the ``; MODULE also:`` and ``; never:`` clauses) is documented
under it in scmp_sim/README.md; :func:`_parse_contracts` reads it, :func:`_violations` checks a
graph against it, and both are tested on a made-up table and graph here.

Imports: the standard library and pytest (nothing of the project: no module is imported).
"""

from __future__ import annotations

import ast
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("scmp_sim", "planner", "perception")
README = REPO / "scmp_sim" / "README.md"
#: The header of the package table whose last column the contracts are read from.
TABLE_HEADER = ("package / module", "contract", "may import")
#: What ``stdlib only`` allows of what is not a project module.
STDLIB = frozenset(sys.stdlib_module_names)


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for p in sorted((REPO / pkg).rglob("*.py")):
            parts = list(p.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = p
    return mods


MODULES = _modules()


def _owner(name: str) -> str | None:
    """The project module that ``name`` (a module or a name inside one) belongs to."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _targets(mod: str, path: Path, node: ast.AST) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    assert isinstance(node, ast.ImportFrom)
    if node.level:
        base = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        prefix = ".".join(base + ([node.module] if node.module else []))
    else:
        prefix = node.module or ""
    return [f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in MODULES else prefix for a in node.names]


def _all_imports(mod: str, path: Path) -> tuple[set[str], set[str]]:
    """(project modules, top-level names of the other modules: stdlib or third-party) that
    ``mod`` (the file ``path``) imports anywhere in it."""
    project: set[str] = set()
    other: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            for t in _targets(mod, path, node):
                if o := _owner(t):
                    project.add(o)
                elif not (isinstance(node, ast.ImportFrom) and node.level):
                    other.add(t.split(".")[0])
    project.discard(mod)
    return project, other


IMPORTS = {m: _all_imports(m, p) for m, p in MODULES.items()}
GRAPH = {m: project for m, (project, _) in IMPORTS.items()}
EXTERNAL = {m: other for m, (_, other) in IMPORTS.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            nxt = next(it, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on.add(nxt)
                    work.append((nxt, iter(sorted(graph.get(nxt, ())))))
                elif nxt in on:
                    low[v] = min(low[v], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


# --- the "may import" table -------------------------------------------------------------------

@dataclass(frozen=True)
class Contract:
    """One row of the package table. own: the module or package the row is about (its modules
    may import each other); allowed: the modules and packages every one of its modules may
    import (a package name allows its modules); extra: per module, what only that module may
    import besides; never: what the row says it never imports (checked against the rest of the
    row); stdlib_only: nothing of the project and nothing third-party."""

    own: str
    allowed: frozenset[str] = frozenset()
    extra: dict[str, frozenset[str]] = field(default_factory=dict)
    never: frozenset[str] = frozenset()
    stdlib_only: bool = False


def _row_of(mod: str) -> str:
    """The table row a module belongs to: ``scmp_sim.world.grid`` -> ``scmp_sim.world``,
    ``scmp_sim.errors`` -> itself, ``scmp_sim`` (its ``__init__.py``) -> itself; a module outside
    ``scmp_sim`` -> its top-level package."""
    parts = mod.split(".")
    return ".".join(parts[:2]) if parts[0] == "scmp_sim" else parts[0]


def _covers(name: str, mod: str) -> bool:
    """Whether allowing ``name`` (a module, or a package with everything in it) allows ``mod``;
    ``scmp_sim`` itself stands for its ``__init__.py`` only."""
    return mod == name or (name != "scmp_sim" and mod.startswith(name + "."))


def _strip_reasons(cell: str) -> str:
    """The cell without its parenthetical reasons (nested ones too)."""
    while True:
        shorter = re.sub(r"\([^()]*\)", "", cell)
        if shorter == cell:
            return cell
        cell = shorter


def _parse_contracts(text: str, modules) -> list[Contract]:
    """The contracts of the package table in ``text`` (a README), in table order; ``modules``:
    every project module, to resolve names against. Raises ValueError for what a reader could
    not apply either: a row, name or module that does not exist, a row given twice, a clause
    this format does not have, a ``never`` that the row allows."""
    modules = set(modules)
    lines = text.splitlines()
    head = next((i for i, ln in enumerate(lines) if tuple(_cells(ln)) == TABLE_HEADER), None)
    if head is None:
        raise ValueError(f"no table with the header {' | '.join(TABLE_HEADER)}")
    rows = []
    for ln in lines[head + 2:]:
        if not ln.startswith("|"):
            break
        cells = _cells(ln)
        if len(cells) != len(TABLE_HEADER):
            raise ValueError(f"a row of {len(cells)} cells, not {len(TABLE_HEADER)}: {ln}")
        rows.append((cells[0], cells[-1]))
    everything = {_row_of(m) for m in modules} - {"scmp_sim.__main__"}      # importing it runs the CLI
    contracts: list[Contract] = []
    for key, cell in rows:
        own = _row_name(key, modules)
        if any(c.own == own for c in contracts):
            raise ValueError(f"row {key} given twice")
        allowed: set[str] = set()
        extra: dict[str, frozenset[str]] = {}
        never: set[str] = set()
        stdlib_only = False

        def names(part: str) -> set[str]:
            return {_name(n.strip(), key, modules) for n in part.split(",")}

        for clause in (c.strip() for c in _strip_reasons(cell).split(";")):
            if clause == "stdlib only":
                stdlib_only = True
            elif clause == "nothing of the project":
                pass                                   # third-party and stdlib only: nothing to allow
            elif clause.startswith("everything but "):
                denied = names(clause[len("everything but "):])
                allowed |= {r for r in everything if not any(_covers(d, r) for d in denied)}
            elif clause.startswith("never:"):
                never |= names(clause[len("never:"):])
            elif (m := re.fullmatch(r"([a-z_][a-z0-9_]*) also:(.*)", clause)):
                mod = f"{own}.{m.group(1)}"
                if mod not in modules:
                    raise ValueError(f"row {key}: no module {m.group(1)} in {own}")
                extra[mod] = frozenset(names(m.group(2)))
            else:
                for item in (i.strip() for i in clause.split(",")):
                    if item == "everything":
                        allowed |= everything
                    elif item == "all of the above":
                        allowed |= {c.own for c in contracts}
                    else:
                        allowed |= names(item)
        if stdlib_only and (allowed or extra):
            raise ValueError(f"row {key}: stdlib only, and yet it names project modules")
        granted = allowed | {n for ns in extra.values() for n in ns}
        if clash := sorted(n for n in never if any(_covers(g, n) or _covers(n, g) for g in granted)):
            raise ValueError(f"row {key}: never {', '.join(clash)}, and yet it allows it")
        contracts.append(Contract(own, frozenset(allowed), extra, frozenset(never), stdlib_only))
    return contracts


def _cells(line: str) -> list[str]:
    """The cells of a markdown table row (an escaped ``\\|`` stays inside its cell)."""
    return [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]


def _row_name(key: str, modules: set[str]) -> str:
    """The module a row's first cell names: `` `world/` `` -> ``scmp_sim.world``, `` `errors.py` ``
    -> ``scmp_sim.errors``, `` `__init__.py` `` -> ``scmp_sim``."""
    m = re.fullmatch(r"`([a-z_][a-z0-9_]*)(/|\.py)`", key)
    if not m:
        raise ValueError(f"row {key}: not `package/` or `module.py`")
    own = "scmp_sim" if m.group(1) == "__init__" else f"scmp_sim.{m.group(1)}"
    if own not in modules:
        raise ValueError(f"row {key}: no such module or package in scmp_sim")
    return own


def _name(name: str, key: str, modules: set[str]) -> str:
    """A name of a "may import" cell as a module name: ``planner...`` and ``perception...`` as
    they are, anything else inside ``scmp_sim`` (``vehicle.camera_modes`` ->
    ``scmp_sim.vehicle.camera_modes``); it must name a module or package."""
    if not re.fullmatch(r"[a-z_][a-z0-9_]*(\.[a-z_][a-z0-9_]*)*", name):
        raise ValueError(f"row {key}: {name!r} is not a module name (or a keyword of the table)")
    full = name if name.split(".")[0] in PACKAGES[1:] else f"scmp_sim.{name}"
    if not any(_covers(full, m) for m in modules):
        raise ValueError(f"row {key}: no module or package {name}")
    return full


def _violations(contracts: list[Contract], graph: dict[str, set[str]],
                external: dict[str, set[str]]) -> dict[str, list[str]]:
    """Per module of a row, what it imports that its row does not allow: a project module outside
    its own row and the row's names, or (``stdlib only``) anything not of the standard library."""
    out: dict[str, list[str]] = {}
    for c in contracts:
        for mod in sorted(m for m in graph if _row_of(m) == c.own):
            ok = c.allowed | c.extra.get(mod, frozenset())
            bad = sorted(t for t in graph[mod] if _row_of(t) != c.own and not any(_covers(a, t) for a in ok))
            if c.stdlib_only:
                bad += sorted(x for x in external.get(mod, ()) if x not in STDLIB)
            if bad:
                out[mod] = bad
    return out


def test_the_graph_is_read():
    # the walk sees the packages and their imports (a broken walk would pass the checks below)
    assert {"scmp_sim.cli", "scmp_sim.assembly", "planner.online", "perception.api"} <= set(MODULES)
    assert "scmp_sim.assembly" in GRAPH["scmp_sim.cli.run"]
    assert "planner.model" in GRAPH["scmp_sim.errors"]


def test_type_only_and_function_level_imports_count(tmp_path):
    f = tmp_path / "made_up.py"
    f.write_text("from typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n    from scmp_sim.assembly import RunSpec\n\n"
                 "def f():\n    from ..world import scenario\n")
    assert _all_imports("scmp_sim.bench.made_up", f) == ({"scmp_sim.assembly", "scmp_sim.world.scenario"}, {"typing"})


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    assert _cycles(GRAPH) == []


def test_nothing_outside_the_cli_imports_it():
    offenders = {m: sorted(t for t in ts if t == "scmp_sim.cli" or t.startswith("scmp_sim.cli."))
                 for m, ts in GRAPH.items()
                 if not (m == "scmp_sim.cli" or m.startswith("scmp_sim.cli.")) and m != "scmp_sim.__main__"}
    assert {m: t for m, t in offenders.items() if t} == {}


@pytest.mark.parametrize("pkg,forbidden", [("planner", ("scmp_sim", "perception")), ("perception", ("scmp_sim",))])
def test_lower_layers_do_not_import_upper_ones(pkg, forbidden):
    bad = {m: sorted(t for t in ts if t.split(".")[0] in forbidden)
           for m, ts in GRAPH.items() if m.split(".")[0] == pkg}
    assert {m: t for m, t in bad.items() if t} == {}


def test_one_place_assembles_a_run():
    # the mission loop and the vehicle factory are wired together only by the composition root
    users = sorted(m for m, ts in GRAPH.items() if "scmp_sim.mission.loop" in ts)
    assert users == ["scmp_sim.assembly"]


@pytest.fixture(scope="module")
def contracts() -> list[Contract]:
    return _parse_contracts(README.read_text(), MODULES)


def test_every_module_of_scmp_sim_has_a_row(contracts):
    rows = {c.own for c in contracts}
    assert {"scmp_sim.links", "scmp_sim.command_defaults", "scmp_sim.world", "scmp_sim.cli"} <= rows
    assert sorted({_row_of(m) for m in MODULES if m.split(".")[0] == "scmp_sim"} - rows) == []


def test_modules_import_only_what_their_row_allows(contracts):
    assert _violations(contracts, GRAPH, EXTERNAL) == {}


#: A made-up package table: rows `a.py` ... `cli/` over the made-up modules below.
MADE_UP_TABLE = """# made up

| package / module | contract | may import |
|---|---|---|
| `a.py` | the bottom: \\| an escaped bar stays in its cell | stdlib only |
| `p/` | a package | a, planner.model (a reason, with a comma; and a semicolon); x also: q (only x) |
| `q/` | another | p, perception; never: cli (the reader's note) |
| `root.py` | the top | all of the above |
| `bench/` | benchmarks | everything but cli |
| `cli/` | the command line | everything (the lot) |

Not the table: | `q/` | x | cli |
"""
MADE_UP_MODULES = {"scmp_sim", "scmp_sim.a", "scmp_sim.p", "scmp_sim.p.x", "scmp_sim.p.y", "scmp_sim.q",
                   "scmp_sim.q.z", "scmp_sim.root", "scmp_sim.bench", "scmp_sim.cli", "scmp_sim.__main__",
                   "planner.model", "planner.online", "perception.types"}


def test_the_table_parser_reads_each_clause():
    c = {x.own: x for x in _parse_contracts(MADE_UP_TABLE, MADE_UP_MODULES)}
    assert list(c) == ["scmp_sim.a", "scmp_sim.p", "scmp_sim.q", "scmp_sim.root", "scmp_sim.bench", "scmp_sim.cli"]
    assert c["scmp_sim.a"] == Contract("scmp_sim.a", stdlib_only=True)
    assert c["scmp_sim.p"].allowed == {"scmp_sim.a", "planner.model"}
    assert c["scmp_sim.p"].extra == {"scmp_sim.p.x": {"scmp_sim.q"}}
    assert c["scmp_sim.q"].allowed == {"scmp_sim.p", "perception"} and c["scmp_sim.q"].never == {"scmp_sim.cli"}
    assert c["scmp_sim.root"].allowed == {"scmp_sim.a", "scmp_sim.p", "scmp_sim.q"}
    every = {"scmp_sim", "scmp_sim.a", "scmp_sim.p", "scmp_sim.q", "scmp_sim.root", "scmp_sim.bench", "scmp_sim.cli",
             "planner", "perception"}
    assert c["scmp_sim.bench"].allowed == every - {"scmp_sim.cli"} and c["scmp_sim.cli"].allowed == every


@pytest.mark.parametrize("row,error", [
    ("| `a.py` | x | nosuch |", "no module or package nosuch"),
    ("| `a.py` | x | p.w |", "no module or package p.w"),
    ("| `nosuch/` | x | a |", "no such module"),
    ("| `a.py` | x | `p` |", "not a module name"),
    ("| `a.py` | x | stdlib only; p |", "stdlib only, and yet"),
    ("| `p/` | x | q; w also: a |", "no module w in scmp_sim.p"),
    ("| `p/` | x | q; never: q.z |", "never scmp_sim.q.z, and yet it allows it"),
    ("| `p/` | x | a |\n| `p/` | y | a |", "given twice"),
    ("| `p/` | x |", "a row of 2 cells"),
])
def test_the_table_parser_refuses_what_it_cannot_apply(row, error):
    table = "| package / module | contract | may import |\n|---|---|---|\n" + row + "\n"
    with pytest.raises(ValueError, match=re.escape(error)):
        _parse_contracts(table, MADE_UP_MODULES)


def test_the_checker_finds_what_a_row_does_not_allow():
    contracts = _parse_contracts(MADE_UP_TABLE, MADE_UP_MODULES)
    graph = {"scmp_sim.a": set(), "scmp_sim.p": {"scmp_sim.p.x"},
             "scmp_sim.p.x": {"scmp_sim.p.y", "scmp_sim.a", "scmp_sim.q.z"},      # own package, a, and q: x only
             "scmp_sim.p.y": {"scmp_sim.q", "planner.model", "planner.online"},   # q: x only; planner.model only
             "scmp_sim.q": {"scmp_sim.p.y", "perception.types"}, "scmp_sim.q.z": {"scmp_sim.cli"},
             "scmp_sim.root": {"scmp_sim.q.z", "scmp_sim.bench"},
             "scmp_sim.bench": {"scmp_sim.root", "planner.online", "scmp_sim.cli"},
             "scmp_sim.cli": {"scmp_sim.bench", "perception.types"}, "scmp_sim.__main__": {"scmp_sim.cli"}}
    external = {"scmp_sim.a": {"__future__", "os", "numpy"}, "scmp_sim.p": {"numpy"}}
    assert _violations(contracts, graph, external) == {
        "scmp_sim.a": ["numpy"],                                # third-party in a stdlib-only row
        "scmp_sim.p.y": ["planner.online", "scmp_sim.q"],
        "scmp_sim.q.z": ["scmp_sim.cli"],
        "scmp_sim.root": ["scmp_sim.bench"],                    # below it in the table
        "scmp_sim.bench": ["scmp_sim.cli"],
    }
    # only the rows given are checked (test_every_module_of_scmp_sim_has_a_row: none is missing)
    assert _violations(contracts[:1], graph, external) == {"scmp_sim.a": ["numpy"]}


# ------------------------------------------------------------------------ lazy imports

#: What a function-level import may defer: a dependency whose import costs noticeable time or
#: memory (or is optional), named in a comment beside it (README: "a lazy import names the heavy
#: dependency it defers").
HEAVY = ("torch", "cv2", "matplotlib", "meshcat", "dask", "pybullet", "numba", "trimesh", "pymavlink", "osmium",
         "shapely", "pycocotools", "imageio", "ffmpeg", "yaml", "embreex", "mavsdk", "zmq", "pyproj")


def lazy_imports_without_reason(path: Path) -> list[str]:
    """Imports inside a function of ``path`` without a comment saying what heavy dependency
    they defer: a comment on the import's line or in the comment lines right above it (or above
    the run of imports it belongs to) that names a :data:`HEAVY` dependency, or any comment
    where the import itself is of one (``import cv2  # only to read a frame``); and stdlib
    imports inside a function (nothing to defer: they go to the top)."""
    lines = path.read_text().splitlines()
    out = []
    for fn in ast.walk(ast.parse("\n".join(lines), str(path))):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(fn):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            first = (node.names[0].name if isinstance(node, ast.Import) else node.module or "").split(".")[0]
            where = f"{path.relative_to(REPO)}:{node.lineno}: {lines[node.lineno - 1].strip()}"
            if not getattr(node, "level", 0) and first in sys.stdlib_module_names:
                out.append(where + "  (stdlib: import it at module top)")
                continue
            text = [lines[k] for k in range(node.lineno - 1, node.end_lineno)]
            k = node.lineno - 2
            while k >= 0 and (lines[k].strip().startswith(("from ", "import ", ")")) or not lines[k].strip()
                              or lines[k].startswith((" " * 8, "\t")) and lines[k].strip().endswith((",", "("))):
                k -= 1                         # over the run of imports (and their continuation lines)
            while k >= 0 and lines[k].strip().startswith("#"):
                text.append(lines[k])
                k -= 1
            comments = " ".join(t.split("#", 1)[1] for t in text if "#" in t)
            if not (any(re.search(rf"\b{h}\b", comments) for h in HEAVY) or (comments and first in HEAVY)):
                out.append(where)
    return out


def test_the_lazy_import_check_sees_a_reason_and_its_absence(tmp_path):
    f = REPO / "tests" / "_lazy_probe.py"
    try:
        f.write_text("def a():\n    # torch: heavy\n    import perception.detector\n    import perception.nms\n\n"
                     "def b():\n    import perception.nms  # light\n\n"
                     "def c():\n    import json\n\n"
                     "def d():\n    from perception import loss  # cv2 only here\n\n"
                     "def e():\n    import matplotlib  # a figure\n    import cv2\n")
        found = lazy_imports_without_reason(f)
        assert [x.split(": ", 1)[1] for x in found] == ["import perception.nms  # light",
                                                        "import json  (stdlib: import it at module top)",
                                                        "import cv2"]
    finally:
        f.unlink()


def test_every_lazy_import_names_the_heavy_dependency_it_defers():
    bad = [x for p in MODULES.values() for x in lazy_imports_without_reason(p)]
    assert bad == [], f"{len(bad)} lazy imports without a reason:\n" + "\n".join(bad)
