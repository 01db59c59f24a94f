"""No import circles in tacticli (house style): the graph of every ``tacticli`` import, at module
level and inside functions (a lazy import still ties the two modules together), read with ast."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import tacticli

ROOT = Path(tacticli.__file__).parent


def _modules() -> dict[str, Path]:
    out = {}
    for f in ROOT.rglob("*.py"):
        parts = ["tacticli", *f.relative_to(ROOT).with_suffix("").parts]
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def _graph(mods: dict[str, Path]) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """(module-level edges, every edge) between tacticli modules; a module's import of its own
    package (``__init__``, which runs anyway) is left out, as is ``if TYPE_CHECKING:``."""

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    top: dict[str, set[str]] = defaultdict(set)
    every: dict[str, set[str]] = defaultdict(set)
    for mod, f in mods.items():
        pkg = mod if f.name == "__init__.py" else mod.rpartition(".")[0]

        def visit(node: ast.AST, lazy: bool, mod: str = mod, pkg: str = pkg) -> None:
            for ch in ast.iter_child_nodes(node):
                if isinstance(ch, ast.If) and "TYPE_CHECKING" in ast.unparse(ch.test):
                    continue
                names: list[str] = []
                if isinstance(ch, ast.Import):
                    names = [a.name for a in ch.names]
                elif isinstance(ch, ast.ImportFrom):
                    base = ch.module or ""
                    if ch.level:
                        up = pkg.split(".")[: len(pkg.split(".")) - ch.level + 1]
                        base = ".".join([*up, base] if base else up)
                    names = [base, *(f"{base}.{a.name}" for a in ch.names)]
                for n in names:
                    r = resolve(n) if n.startswith("tacticli") else None
                    if r and r != mod and not mod.startswith(r + "."):
                        every[mod].add(r)
                        if not lazy:
                            top[mod].add(r)
                visit(ch, lazy or isinstance(ch, ast.FunctionDef | ast.AsyncFunctionDef))

        visit(ast.parse(f.read_text(encoding="utf-8")), False)
    return top, every


def _circles(graph: dict[str, set[str]]) -> set[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: set[frozenset[str]] = set()
    for root in list(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.get(root, ()))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = set()
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.add(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.add(frozenset(comp))
    return out


def test_the_graph_finds_a_circle_it_is_shown():
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == {frozenset("abc")}
    assert _circles({"a": {"b"}, "b": set()}) == set()


def test_no_import_circles():
    top, every = _graph(_modules())
    assert "tacticli.cli.main" in every["tacticli._entry"]  # the graph sees lazy imports
    assert _circles(top) == set()
    assert _circles(every) == set()
