"""The runtime's import structure: no import inside a function body (the usual way to dodge an
import cycle) and no cycle among the runtime modules' top-level ``from .x import`` statements."""

from __future__ import annotations

import ast

from tests.conftest import REPO

RUNTIME = REPO / "runtime"


def _modules() -> dict[str, ast.Module]:
    return {p.stem: ast.parse(p.read_text(), filename=str(p))
            for p in sorted(RUNTIME.glob("*.py"))}


def _local_imports(tree: ast.Module) -> set[str]:
    """Runtime modules a module imports at its top level (``from . import x``, ``from .x
    import y``)."""
    out: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                out.add(node.module.split(".")[0])
            else:
                out.update(a.name for a in node.names)
    return out


def test_no_import_inside_a_function():
    found = []
    for name, tree in _modules().items():
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                for node in ast.walk(fn):
                    if isinstance(node, (ast.Import, ast.ImportFrom)):
                        found.append(f"runtime/{name}.py:{node.lineno}")
    assert not found, f"imports inside functions: {found}"


def test_no_import_cycle_among_runtime_modules():
    mods = _modules()
    graph = {name: _local_imports(tree) & set(mods) for name, tree in mods.items()}
    assert graph["clips"] >= {"crowd", "stepper"}  # the graph is really built
    done: set[str] = set()

    def visit(node: str, path: list[str]) -> None:
        if node in path:
            raise AssertionError("import cycle: " + " -> ".join(path[path.index(node):]
                                                                + [node]))
        if node in done:
            return
        for dep in sorted(graph[node]):
            visit(dep, path + [node])
        done.add(node)

    for name in sorted(graph):
        visit(name, [])


def test_every_public_runtime_module_declares_all():
    missing = [name for name, tree in _modules().items()
               if not name.startswith("_") and not any(
                   isinstance(n, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__"
                                                     for t in n.targets) for n in tree.body)]
    assert not missing, f"runtime modules without __all__: {missing}"
