"""The package's structure (docs/architecture.md): every import, function-local ones included,
goes to the module's own layer or one below; no circle among the modules; none is over 600
lines.  Read from the source with ast, so nothing is imported."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "granflow_fem"
LAYERS = ("core", "physics", "discretize", "solvers", "chute", "io", "app")
MAX_LINES = 600


def _module(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The granflow_fem modules that ``path`` imports, anywhere in it."""
    name = _module(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("granflow_fem")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("granflow_fem"):
                continue
            out.add(target)
            out |= {f"{target}.{a.name}" for a in node.names}   # a submodule imported by name
    modules = {_module(p) for p in PACKAGE.rglob("*.py")}
    return {m for m in out if m in modules and m != name}


def _layer(module: str) -> int | None:
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else None


SOURCES = sorted(PACKAGE.rglob("*.py"))
GRAPH = {_module(p): _imports(p) for p in SOURCES}


def test_every_module_is_in_a_layer() -> None:
    loose = [m for m in GRAPH if _layer(m) is None
             and m not in ("granflow_fem", "granflow_fem.__main__")]
    assert not loose, loose


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_go_down_the_layers(path: Path) -> None:
    module = _module(path)
    own = _layer(module)
    if own is None:                     # the package itself and its __main__: the command
        return
    up = [m for m in GRAPH[module] if (_layer(m) if _layer(m) is not None else -1) > own]
    assert not up, f"{module} imports from a higher layer: {sorted(up)}"


def test_no_import_circle() -> None:
    state: dict[str, int] = {}          # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for n in sorted(GRAPH[m]):
            if state.get(n) == 1:
                raise AssertionError("import circle: " + " -> ".join(path[path.index(n):] + [n]))
            if n not in state:
                visit(n)
        path.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)


def test_solvers_know_no_granular_physics() -> None:
    """The solvers take forms and functions: of granflow_fem they import the core only."""
    for module, imported in GRAPH.items():
        if _layer(module) == LAYERS.index("solvers"):
            other = {m for m in imported if _layer(m) not in (LAYERS.index("core"),
                                                               LAYERS.index("solvers"))}
            assert not other, f"{module} imports {sorted(other)}"


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_module_over_600_lines(path: Path) -> None:
    assert len(path.read_text().splitlines()) <= MAX_LINES


def test_no_module_is_named_as_its_package() -> None:
    """chute/atlas/atlas.py would read as the package atlas importing itself."""
    same = [str(p.relative_to(PACKAGE)) for p in SOURCES if p.stem == p.parent.name]
    assert not same, same
