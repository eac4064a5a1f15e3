"""The house's layering, checked from the source: no import cycles anywhere, nothing outside the
command line imports it, and one place assembles a run.

The graph is read with ``ast`` (no module is imported): an edge A -> B for every ``import`` or
``from ... import`` in A that names B or a name inside B, at module level or inside a function
(an import inside a function still ties the two modules together), and under
``if TYPE_CHECKING:`` as well: a type-only import is still a dependency of the one module on the
other (a reader, a type checker and the layering see it), so no cycle may run through one either.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("scmp_sim", "planner", "perception")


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


def _imports(mod: str, path: Path) -> set[str]:
    """The project modules that ``mod`` (the file ``path``) imports anywhere in it."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.update(o for t in _targets(mod, path, node) if (o := _owner(t)))
    out.discard(mod)
    return out


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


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


def test_the_graph_is_read():
    # the walk sees the packages and their imports (a broken walk would pass the checks below)
    assert {"scmp_sim.cli", "scmp_sim.assembly", "planner.online", "perception.api"} <= set(MODULES)
    assert "scmp_sim.assembly" in GRAPH["scmp_sim.cli.run"]
    assert "planner.model" in GRAPH["scmp_sim.errors"]


def test_type_only_and_function_level_imports_count(tmp_path):
    f = tmp_path / "made_up.py"
    f.write_text("from typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n    from scmp_sim.assembly import RunSpec\n\n"
                 "def f():\n    from ..world import scenario\n")
    assert _imports("scmp_sim.bench.made_up", f) == {"scmp_sim.assembly", "scmp_sim.world.scenario"}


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
