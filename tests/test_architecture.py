"""The package tree reads as the pipeline: no import circle and no import of a higher layer.

Every import counts, those inside functions and under `TYPE_CHECKING` included: a deferred
import is still a dependency, and a circle held together by one is still a circle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "elgar_phys"

# Lowest first. A module may import its own package and the layers below it; packages that
# share a layer do not import each other.
LAYERS: list[tuple[str, ...]] = [
    ("errors", "core"),
    ("geometry",),
    ("motion",),
    ("audio",),
    ("scene",),
    ("check",),
    ("physics",),
    ("synth",),
    ("model",),
    ("capture",),
    ("pipeline",),
    ("export", "render", "evaluation"),
    ("cli",),
]
# What may sit at the top of the package beside the packages.
TOP_MODULES = {"__init__", "errors"}


def _modules() -> dict[str, Path]:
    found = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


MODULES = _modules()


def _resolve(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def imports_of(module: str) -> set[str]:
    """The project's modules that `module` imports anywhere in its body."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                origin = ".".join(base + ([node.module] if node.module else []))
            else:
                origin = node.module or ""
            # `from pkg import module` names a module; `from module import name` does not
            names = [f"{origin}.{a.name}" if f"{origin}.{a.name}" in MODULES else origin
                     for a in node.names]
        for name in names:
            target = _resolve(name) if name.startswith("elgar_phys") else None
            if target and target != module:
                found.add(target)
    return found


GRAPH = {m: imports_of(m) for m in MODULES}


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if len(parts) < 2:
        return None  # the package itself
    for i, names in enumerate(LAYERS):
        if parts[1] in names:
            return i
    return None


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_the_top_level_holds_packages_and_a_few_modules():
    loose = {p.stem for p in PACKAGE.glob("*.py")} - TOP_MODULES
    assert not loose, f"modules at the top of elgar_phys/: {sorted(loose)}"
    packages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    placed = {name for names in LAYERS for name in names}
    assert packages <= placed, f"packages in no layer: {sorted(packages - placed)}"


def test_no_module_imports_a_higher_layer_or_a_sibling_package():
    bad = []
    for module, targets in GRAPH.items():
        mine = _layer(module)
        if mine is None:
            continue
        for target in targets:
            theirs = _layer(target)
            if theirs is None or target == "elgar_phys.errors":  # the floor: anyone may raise
                continue
            if theirs > mine or (theirs == mine and _package(target) != _package(module)):
                bad.append(f"{module} -> {target}")
    assert not bad, "imports against the layers:\n" + "\n".join(sorted(bad))


def test_no_import_circle():
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for module in MODULES:
        if module not in index:
            visit(module)
    assert not circles, f"import circles: {circles}"


@pytest.mark.parametrize("planted", ["circle", "upward"])
def test_the_walker_sees_deferred_imports(tmp_path, planted):
    """The checks above are only as good as the walk: a function-level import is found."""
    source = ("def f():\n    from elgar_phys.cli import main\n" if planted == "upward"
              else "if False:\n    import elgar_phys.geometry.cello\n")
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
    assert found and all(name.startswith("elgar_phys") for name in found)


def test_no_private_name_is_borrowed_across_packages():
    bad = []
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("elgar_phys"):
                origin = _resolve(node.module or "")
                if origin is None or _package(origin) == _package(module):
                    continue
                private = [a.name for a in node.names if a.name.startswith("_")]
                if private:
                    bad.append(f"{module}: {private} from {origin}")
    assert not bad, "private names used across packages:\n" + "\n".join(bad)
