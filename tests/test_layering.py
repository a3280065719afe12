"""The house's structure: packages depend one way, modules form no cycle, none is too long.

The packages depend one way: dip_swingup -> controllers -> dip_env. Within and across them,
no module imports (directly or through others, at the top or inside a function) a module that
imports it back. Every package directory is installed.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dip_env", "controllers", "dip_swingup")

#: What each package must never import.
FORBIDDEN = {"dip_env": ("controllers", "dip_swingup"), "controllers": ("dip_swingup",)}

#: The longest a module may grow before it holds more than one topic.
MAX_MODULE_LINES = 800


def _modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the three packages."""
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _imported_names(name: str, path: Path) -> set[str]:
    """Every dotted name a module imports, relative imports resolved, at any depth."""
    is_package = path.name == "__init__.py"
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            names.add(module)
            # `from package import module` imports the module.
            names.update(f"{module}.{alias.name}" for alias in node.names)
    return names


def _import_graph() -> dict[str, set[str]]:
    modules = _modules()

    def owner(dotted: str) -> str | None:
        while dotted and dotted not in modules:
            dotted = dotted.rpartition(".")[0]
        return dotted or None

    graph = {}
    for name, path in modules.items():
        deps = {owner(imported) for imported in _imported_names(name, path)}
        graph[name] = {d for d in deps if d and d != name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_never_imports_the_layers_above(package):
    offending = []
    for name, path in _modules().items():
        if name.split(".")[0] != package:
            continue
        for imported in _imported_names(name, path):
            if imported.split(".")[0] in FORBIDDEN[package]:
                offending.append(f"{path.relative_to(ROOT)} imports {imported}")
    assert not offending, offending


def test_no_import_cycle_between_modules():
    assert _cycles(_import_graph()) == []


def test_the_cycle_check_finds_a_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_no_private_import_across_packages():
    """A name with a leading underscore is used only inside the package that defines it (the
    benchmark scripts are a package of their own here)."""
    scripts = {f"benchmarks.{p.stem}": p for p in sorted((ROOT / "benchmarks").glob("*.py"))}
    offending = []
    for name, path in {**_modules(), **scripts}.items():
        package = name.split(".")[0]
        for imported in _imported_names(name, path):
            parts = imported.split(".")
            if parts[0] in PACKAGES and parts[0] != package and any(
                    p.startswith("_") and not p.startswith("__") for p in parts):
                offending.append(f"{path.relative_to(ROOT)} imports {imported}")
    assert not offending, offending


def test_no_module_is_longer_than_one_topic():
    long = {str(path.relative_to(ROOT)): n for path in _modules().values()
            if (n := len(path.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not long, long


def test_every_package_directory_is_installed():
    tomllib = pytest.importorskip("tomllib")
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])
    on_disk = {".".join(p.parent.relative_to(ROOT).parts) for package in PACKAGES
               for p in (ROOT / package).rglob("__init__.py")}
    assert on_disk <= listed, sorted(on_disk - listed)
