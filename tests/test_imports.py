"""Every module of ``tactile_rl`` imports, and no chain of imports among them runs back to
where it started.

The scan is static: every ``import tactile_rl…`` / ``from tactile_rl… import …`` (and
relative import) of each module, at module level and inside functions alike — a
function's import runs when it is called, so ``dense.compare_with_92`` importing ``envs``
while ``envs`` imports ``dense`` was a cycle — except under ``if TYPE_CHECKING:``, which
never runs.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import tactile_rl

PACKAGE_DIR = Path(tactile_rl.__file__).parent


def module_files(package_dir: Path, package: str) -> dict[str, Path]:
    """Dotted module name → file, for every ``.py`` file under ``package_dir``."""
    out: dict[str, Path] = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = [package, *path.relative_to(package_dir).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _runtime_imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.Import | ast.ImportFrom):
            found.append(node)
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for branch in node.orelse:
                visit(branch)
            return
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module → the package's modules it imports at run time (``from pkg import sub``
    names the submodule ``pkg.sub``; ``from pkg import name`` names ``pkg``)."""
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        here = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in _runtime_imports(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names if a.name in modules)
                continue
            base = node.module or ""
            if node.level:
                parts = here.split(".")[: len(here.split(".")) - (node.level - 1)]
                base = ".".join([*parts, base] if base else parts)
            for alias in node.names:
                if f"{base}.{alias.name}" in modules:
                    targets.add(f"{base}.{alias.name}")
                elif base in modules:
                    targets.add(base)
        targets.discard(name)
        graph[name] = targets
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Each cycle found by a depth-first walk, as ``[a, b, …, a]``."""
    cycles: list[list[str]] = []
    state: dict[str, int] = {}  # 1: on the current path, 2: finished
    path: list[str] = []

    def walk(node: str) -> None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append([*path[path.index(nxt):], nxt])
            elif nxt not in state:
                walk(nxt)
        path.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            walk(node)
    return cycles


MODULES = module_files(PACKAGE_DIR, "tactile_rl")


def test_every_module_of_the_package_imports() -> None:
    assert len(MODULES) > 50 and "tactile_rl.families.tactile.dense" in MODULES
    for name in MODULES:
        importlib.import_module(name)


def test_no_import_cycle_in_the_package() -> None:
    graph = import_graph(MODULES)
    # the scan sees real edges: dense imports sensors at module level, envs imports dense in a function
    assert "tactile_rl.families.tactile.sensors" in graph["tactile_rl.families.tactile.dense"]
    assert "tactile_rl.families.tactile.dense" in graph["tactile_rl.families.tactile.envs"]
    assert import_cycles(graph) == []


def test_the_scan_finds_a_cycle_through_a_function_and_skips_type_checking(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg import b\n")
    (pkg / "b.py").write_text("def f():\n    from . import a\n    return a\n")
    (pkg / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import pkg.a\n")
    (pkg / "d.py").write_text("import pkg.c\n")
    graph = import_graph(module_files(pkg, "pkg"))
    assert graph["pkg.c"] == set() and graph["pkg.d"] == {"pkg.c"}
    assert import_cycles(graph) == [["pkg.a", "pkg.b", "pkg.a"]]


@pytest.mark.parametrize("line", ["import pkg.b", "from pkg.b import x", "from .b import x", "from . import b"])
def test_the_scan_reads_every_import_form(tmp_path: Path, line: str) -> None:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text(line + "\n")
    (pkg / "b.py").write_text("x = 1\n")
    assert import_graph(module_files(pkg, "pkg"))["pkg.a"] == {"pkg.b"}
