"""The house plan holds in the imports: core/ is pure numerics, stages read each other's artefacts through io/, and no
two modules import each other (function-level imports included)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "owks_cli"


def _imports() -> dict[str, set[str]]:
    """Each owks_cli module -> the owks_cli modules it imports anywhere in its file."""
    names = {}
    for f in PACKAGE.rglob("*.py"):
        parts = f.relative_to(PACKAGE.parent).with_suffix("").parts
        names[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    graph: dict[str, set[str]] = {m: set() for m in names}
    for module, f in names.items():
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("owks_cli"):
                hits = {f"{node.module}.{a.name}" for a in node.names} & names.keys()
                graph[module] |= hits or ({node.module} & names.keys())
            elif isinstance(node, ast.Import):
                graph[module] |= {a.name for a in node.names} & names.keys()
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                on.discard(w)
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                out.append(sorted(part))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_two_modules_import_each_other():
    graph = _imports()
    graph["owks_cli"] = set()  # the package's lazy re-exports (owks_cli.__getattr__) are not an import of its own
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_planted_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_core_imports_nothing_but_core_and_errors():
    for module, targets in _imports().items():
        if module.startswith("owks_cli.core"):
            outside = {t for t in targets if not t.startswith("owks_cli.core") and t != "owks_cli.errors"}
            assert not outside, f"{module} imports {sorted(outside)}"


def test_artefacts_are_read_back_through_io_not_through_another_stage():
    """A stage's readers (``read_*``, ``load_*``) live in io/: no stage takes one from another stage module."""
    for f in (PACKAGE / "stages").glob("*.py"):
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("owks_cli.stages"):
                readers = [a.name for a in node.names if a.name.startswith(("read_", "load_"))]
                assert not readers, f"{f.relative_to(PACKAGE.parent)} takes {readers} from {node.module}"
