"""The package's layers (docs/design.md): each module imports only from its own layer or below,
the import graph has no cycle, and no function-local import hides an upward or circular one.

Read from the source with ``ast`` (nothing is imported), so a violation fails here whatever the
import order at run time happens to be.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

PKG = pathlib.Path(__file__).resolve().parents[1] / "stagedrone_jax"

#: lowest first; a module's layer is that of its sub-package (root modules listed by name)
LAYERS = ["numerics", "components", "aero", "system", "analyses", "io", "app", "cli"]
ROOT_LAYER = {"_resources": "numerics", "cli": "cli", "__main__": "cli", "__init__": "cli"}
#: only the command line and the report-section registry import lazily, so that a command
#: loads only what it uses (the cycle test still sees these imports)
# the config loader reads a rotor.geometry_file at load (radius, blade count) but must not import
# NumPy or JAX for every config (tests/test_memory_estimate.py): its readers load only then
LAZY_IMPORTS_ALLOWED = {
    "stagedrone_jax.cli",
    "stagedrone_jax.app.reproduce",
    "stagedrone_jax.io.config.loader",
}


def _module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _layer(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1:
        return LAYERS.index("cli")  # the package itself: its public API
    name = parts[1]
    return LAYERS.index(ROOT_LAYER.get(name, name))


def _imports(path: pathlib.Path):
    """(imported module, line, is_function_local) for every stagedrone_jax import in a file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    me = _module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    local_lines = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            for sub in ast.walk(node):
                if isinstance(sub, ast.Import | ast.ImportFrom):
                    local_lines.add(sub.lineno)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("stagedrone_jax"):
                continue
            targets = [mod]
            if node.module is None or mod == "stagedrone_jax" or _is_package(mod):
                targets = [
                    f"{mod}.{a.name}" if _exists(f"{mod}.{a.name}") else mod for a in node.names
                ]
            for t in targets:
                yield t, node.lineno, node.lineno in local_lines
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("stagedrone_jax"):
                    yield a.name, node.lineno, node.lineno in local_lines


def _exists(module: str) -> bool:
    rel = pathlib.Path(*module.split(".")[1:])
    return (PKG / rel).with_suffix(".py").is_file() or (PKG / rel / "__init__.py").is_file()


def _is_package(module: str) -> bool:
    return (PKG / pathlib.Path(*module.split(".")[1:]) / "__init__.py").is_file()


def _graph():
    graph = {}
    for path in sorted(PKG.rglob("*.py")):
        me = _module_name(path)
        graph[me] = [(t, line, local) for t, line, local in _imports(path) if t != me]
    return graph


GRAPH = _graph()


def test_every_module_has_a_layer():
    for module in GRAPH:
        _layer(module)  # raises ValueError for a folder that is not a layer


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_only_from_its_layer_or_below(module):
    mine = _layer(module)
    upward = [
        f"line {line}: {target} ({LAYERS[_layer(target)]})"
        for target, line, _ in GRAPH[module]
        if _layer(target) > mine
    ]
    assert not upward, f"{module} ({LAYERS[mine]}) imports from above: {upward}"


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_no_function_local_imports_of_the_package(module):
    if module in LAZY_IMPORTS_ALLOWED:
        return
    local = [f"line {line}: {t}" for t, line, is_local in GRAPH[module] if is_local]
    assert not local, f"{module} imports inside functions: {local}"


def _find_cycle(graph):
    state, stack = {}, []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for t, _, _ in graph.get(n, []):
            if t.startswith(n + ".") or n == "stagedrone_jax":
                continue  # a package's __init__ may re-export its own modules
            if state.get(t) == 1:
                return stack[stack.index(t) :] + [t]
            if state.get(t) is None:
                found = visit(t)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in graph:
        if state.get(n) is None:
            found = visit(n)
            if found:
                return found
    return None


def test_no_import_cycle():
    cycle = _find_cycle(GRAPH)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_cycle_finder_finds_a_cycle():
    # the check above must be able to fail
    fake = {"a": [("b", 1, False)], "b": [("c", 1, False)], "c": [("a", 9, True)]}
    assert _find_cycle(fake) == ["a", "b", "c", "a"]
    assert _find_cycle({"a": [("b", 1, False)], "b": []}) is None
