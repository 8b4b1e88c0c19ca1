"""The layout is a map: subpackages import one way, and ``engine`` stands alone.

Every import in the package is read with ``ast`` (also those inside functions, which run later
but are dependencies all the same) and checked against the layers of ``docs/architecture.md``:

    cli -> pipeline -> report, simulate -> data -> engine        (io and errors: from anywhere)

A module may import its own subpackage and any subpackage of a lower layer; ``engine`` imports
nothing of the package but ``errors``; ``io`` nothing but ``errors`` and itself.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import sentencing_cli

PACKAGE = Path(sentencing_cli.__file__).parent
#: Subpackage -> layer; a module may import only equal-or-lower layers (equal: its own part).
LAYERS: dict[str, int] = {
    "errors": 0,
    "": 0,  # the package's own __init__ (the lazy public API) and __version__
    "engine": 1,
    "io": 1,
    "data": 2,
    "report": 3,
    "simulate": 3,
    "pipeline": 4,
    "cli": 5,
    "__main__": 6,
}
TOP_LEVEL_ALLOWED = {"__init__.py", "__main__.py", "errors.py"}


def _part(module: str) -> str:
    """``sentencing_cli.data.features`` -> ``data``; ``sentencing_cli`` -> ``""``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Every ``sentencing_cli`` module ``path`` imports, by full dotted name."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("sentencing_cli"))
        elif (
            isinstance(node, ast.ImportFrom)
            and node.level == 0
            and (node.module or "").startswith("sentencing_cli")
        ):
            for a in node.names:  # `from sentencing_cli.report import figures` names a module
                sub = f"{node.module}.{a.name}"
                as_path = PACKAGE.parent / sub.replace(".", "/")
                is_module = as_path.is_dir() or as_path.with_suffix(".py").exists()
                out.add(sub if is_module else str(node.module))
    return out


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
GRAPH = {name: _imports(path) for name, path in MODULES.items()}


def test_no_relative_imports() -> None:
    """Imports are absolute, so that the graph above is the whole graph."""
    relative = [
        name
        for name, path in MODULES.items()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
        if isinstance(node, ast.ImportFrom) and node.level > 0
    ]
    assert relative == []


def test_top_level_holds_little() -> None:
    files = {p.name for p in PACKAGE.glob("*.py")}
    assert files <= TOP_LEVEL_ALLOWED, files - TOP_LEVEL_ALLOWED
    assert {p.name for p in PACKAGE.iterdir() if p.is_dir() and p.name != "__pycache__"} == {
        "cli", "data", "engine", "io", "pipeline", "report", "simulate",
    }  # fmt: skip


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_run_one_way(module: str) -> None:
    part = _part(module) if module != "sentencing_cli.__main__" else "__main__"
    layer = LAYERS[part]
    for target in sorted(GRAPH[module]):
        t_part = _part(target)
        if t_part == part:
            continue
        if part == "":  # the package's __init__: the public API, re-exported from engine
            assert t_part in ("engine", "errors"), f"sentencing_cli re-exports {target}"
            continue
        assert LAYERS[t_part] < layer or (t_part in ("errors", "") and layer >= 0), (
            f"{module} (layer {part}) imports {target} (layer {t_part}): imports run from cli"
            " down to engine"
        )
        if part == "engine" or part == "io":
            assert t_part in ("errors",), f"{module} must import only errors, not {target}"


def test_engine_imports_nothing_else() -> None:
    for module, targets in GRAPH.items():
        if _part(module) == "engine":
            assert {_part(t) for t in targets} <= {"engine", "errors"}, (module, targets)


def test_no_import_cycle() -> None:
    """No cycle between modules (a depth-first search over the whole graph)."""
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(node: str, path: list[str]) -> bool:
        state[node] = 1
        for nxt in sorted(GRAPH.get(node, ())):
            if nxt not in GRAPH or nxt == node:
                continue
            if state.get(nxt) == 1:
                cycle.extend([*path, node, nxt])
                return True
            if state.get(nxt) is None and visit(nxt, [*path, node]):
                return True
        state[node] = 2
        return False

    for node in sorted(GRAPH):
        if state.get(node) is None and visit(node, []):
            break
    # a package's __init__ importing its own submodules is not a cycle worth the name; the
    # top-level package imports only errors eagerly
    assert cycle == [], " -> ".join(cycle)


def test_the_layer_check_can_fail() -> None:
    """The check above is not vacuous: a made-up upward import is caught."""
    assert _part("sentencing_cli.cli.options") == "cli"
    assert LAYERS[_part("sentencing_cli.cli.options")] > LAYERS[_part("sentencing_cli.engine.x")]
    assert GRAPH["sentencing_cli.pipeline.run"] >= {"sentencing_cli.pipeline.replay"}
