"""Data flows one way in qlmujoco.fleet and qlmujoco.mapf: no circle in their import graph.

Every import is counted, at module level or inside a function (a lazy import still makes two
modules depend on each other), read from the source with ast, not by importing it.
"""

import ast
from pathlib import Path

import pytest

import qlmujoco

ROOT = Path(qlmujoco.__file__).resolve().parent
PACKAGES = ("fleet", "mapf")


def module_name(path: Path, base: Path = ROOT.parent) -> str:
    parts = path.relative_to(base).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, known: set[str], base: Path = ROOT.parent) -> set[str]:
    """The modules of ``known`` that the file at ``path`` imports (relative imports resolved;
    ``from . import x`` counts module ``x`` when it is one)."""
    name = module_name(path, base)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                base = ".".join(base + ([node.module] if node.module else []))
            else:
                base = node.module
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:  # qlmujoco.fleet.layout.Library -> qlmujoco.fleet.layout
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


def import_graph() -> dict[str, set[str]]:
    files = [p for pkg in PACKAGES for p in sorted((ROOT / pkg).glob("*.py"))]
    known = {module_name(p) for p in files}
    return {module_name(p): imports_of(p, known) for p in files}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One circle of ``graph`` as a list of modules (first repeated at the end), or None; a
    package's ``__init__`` importing its own submodules is no circle (Python loads it first)."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    stack: list[str] = []

    def visit(u: str) -> list[str] | None:
        state[u] = 1
        stack.append(u)
        for v in sorted(graph.get(u, ())):
            if u.startswith(v + "."):
                continue  # a submodule importing its own package's __init__ (it is loaded first anyway)
            if state.get(v) == 1:
                return stack[stack.index(v):] + [v]
            if v not in state:
                found = visit(v)
                if found:
                    return found
        stack.pop()
        state[u] = 2
        return None

    for u in sorted(graph):
        if u not in state:
            found = visit(u)
            if found:
                return found
    return None


def test_the_cycle_finder_finds_a_hand_made_circle_and_passes_a_chain():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"a.x"}, "a.x": {"a"}}) is None  # a package and its submodule


def test_a_lazy_import_inside_a_function_counts(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    src = pkg / "one.py"
    src.write_text("def f():\n    from . import two\n    from .three import g\n")
    assert imports_of(src, {"pkg.one", "pkg.two", "pkg.three"}, tmp_path) == {"pkg.two", "pkg.three"}


def test_the_fleet_and_mapf_packages_import_without_a_circle():
    graph = import_graph()
    assert "qlmujoco.fleet.centralized" in graph and "qlmujoco.mapf.cbs" in graph
    assert "qlmujoco.mapf.cbs" in graph["qlmujoco.fleet.centralized"]  # the graph sees real imports
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)


@pytest.mark.parametrize("module", ["qlmujoco.mapf.space_time_astar", "qlmujoco.mapf.prioritized",
                                    "qlmujoco.mapf.cbs", "qlmujoco.mapf.conflicts"])
def test_the_mapf_algorithms_need_nothing_of_the_fleet(module):
    """The MAPF algorithms are readable alone: they import only their own package (and numpy)."""
    graph = import_graph()
    seen, todo = set(), [module]
    while todo:
        u = todo.pop()
        for v in graph[u]:
            if v not in seen:
                seen.add(v)
                todo.append(v)
    assert not any(v.startswith("qlmujoco.fleet") for v in seen), sorted(seen)
