"""Every module of ``tactile_rl`` imports, no chain of imports among them runs back to where
it started, and no import runs against the layer order of ``docs/architecture.md`` (Layers).

The scan is static: every ``import tactile_rl…`` / ``from tactile_rl… import …`` (and
relative import) of each module, at module level and inside functions alike — a
function's import runs when it is called, so ``dense.compare_with_92`` importing ``envs``
while ``envs`` imports ``dense`` was a cycle. The cycle check leaves out imports under
``if TYPE_CHECKING:``, which never run; the layer check counts them, because a type named
from a layer above is a dependency on that layer all the same (none is needed today).

The layer order is read from ``docs/architecture.md``, its one source: a numbered list under
``## Layers``, top layer first, each line naming its parts (``tactile_rl.X``, or ``tactile_rl``
for the package's own ``__init__``) before an em dash. A module's part is ``tactile_rl.X`` of
its dotted name. Within a part any import goes; across parts a module imports only parts of
layers below its own — peers on one line import neither each other — and every part of the
package is on the list.
"""

from __future__ import annotations

import ast
import importlib
import re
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


def _imports(tree: ast.AST, *, type_checking: bool = False) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement of ``tree``, in functions too; those under ``if TYPE_CHECKING:``
    only with ``type_checking``."""
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.Import | ast.ImportFrom):
            found.append(node)
        if not type_checking and isinstance(node, ast.If) and _is_type_checking(node.test):
            for branch in node.orelse:
                visit(branch)
            return
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def import_graph(modules: dict[str, Path], *, type_checking: bool = False) -> dict[str, set[str]]:
    """Module → the package's modules it imports at run time (``from pkg import sub``
    names the submodule ``pkg.sub``; ``from pkg import name`` names ``pkg``); with
    ``type_checking`` also those it imports under ``if TYPE_CHECKING:``."""
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        here = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in _imports(ast.parse(path.read_text(), str(path)), type_checking=type_checking):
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


def documented_layers(markdown: str) -> list[tuple[str, ...]]:
    """The parts of each layer, top first, from the numbered list under ``## Layers``:
    ``1. `tactile_rl.cli`, `tactile_rl.cluster` — what they are``."""
    section = markdown.split("\n## Layers\n", 1)[1].split("\n## ", 1)[0]
    layers: list[tuple[str, ...]] = []
    for line in section.splitlines():
        if match := re.match(r"(\d+)\. (.+?) — ", line):
            assert int(match[1]) == len(layers) + 1, f"layer {match[1]} out of order: {line}"
            layers.append(tuple(re.findall(r"`([\w.]+)`", match[2])))
    return layers


def part_of(module: str) -> str:
    """``pkg.sub.mod`` → ``pkg.sub``; the package itself (its ``__init__``) is its own part."""
    return ".".join(module.split(".")[:2])


def layer_violations(graph: dict[str, set[str]], layers: list[tuple[str, ...]]) -> list[str]:
    """``a -> b`` for each import of ``graph`` not from a part to a part of a lower layer
    (or within one part), and ``a: in no layer`` for a module whose part the layers lack."""
    level = {part: n for n, parts in enumerate(layers) for part in parts}
    found: list[str] = []
    for module, targets in sorted(graph.items()):
        here = part_of(module)
        if here not in level:
            found.append(f"{module}: in no layer")
            continue
        found += [f"{module} -> {target}" for target in sorted(targets)
                  if part_of(target) != here and level.get(part_of(target), -1) <= level[here]]
    return found


MODULES = module_files(PACKAGE_DIR, "tactile_rl")
ARCHITECTURE = Path(__file__).parents[1] / "docs" / "architecture.md"
LAYERS = documented_layers(ARCHITECTURE.read_text())
KNOWN_UPWARD: dict[str, str] = {
    # Each names a helper that families use but the report layer holds; moving it down
    # (as report/figures.py moved to families/figures.py) removes its lines here, and the
    # test fails until they are removed, so this list only shrinks.
    "tactile_rl.families.contour.report -> tactile_rl.report.compare": "ComparedTable, PaperPart, bases",
    "tactile_rl.families.curricula.report -> tactile_rl.report.compare": "ComparedTable, PaperPart, bases",
    "tactile_rl.families.tactile.report -> tactile_rl.report.compare": "ComparedTable, PaperPart, bases",
}
"""The imports against the layer order that are known and not yet moved, with what they import."""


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


def test_the_layers_are_read_from_the_architecture_page() -> None:
    assert LAYERS[0] == ("tactile_rl.cli", "tactile_rl.cluster") and LAYERS[-1] == ("tactile_rl.errors", "tactile_rl")
    parts = [part for layer in LAYERS for part in layer]
    assert len(parts) == len(set(parts)), "a part is on two layers"
    assert parts.index("tactile_rl.report") < parts.index("tactile_rl.families") < parts.index("tactile_rl.analysis")


def test_no_import_runs_against_the_documented_layer_order() -> None:
    graph = import_graph(MODULES, type_checking=True)
    # the graph holds the edges the layers allow: cli → runner, runner → store, families → analysis
    assert "tactile_rl.runner.worker" in graph["tactile_rl.cli"]
    assert "tactile_rl.families.figures" in graph["tactile_rl.families.tactile.figures"]
    assert layer_violations(graph, LAYERS) == sorted(KNOWN_UPWARD)


def test_the_layer_check_finds_upward_peer_type_checking_and_unplaced_imports(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    for sub in ("top", "mid", "peer", "low"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "top" / "a.py").write_text("import pkg.mid\nfrom pkg.low import x\n")  # down: allowed
    (pkg / "mid" / "b.py").write_text("def f():\n    from pkg.top import a\n    return a\n")  # up, in a function
    (pkg / "mid" / "c.py").write_text("from . import b\nfrom pkg import peer\n")  # own part; a peer
    (pkg / "low" / "x.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import pkg.mid\n")
    (pkg / "stray.py").write_text("")
    layers = documented_layers("# P\n\n## Layers\n\n1. `pkg.top` — the top\n2. `pkg.mid`, `pkg.peer` — peers\n"
                               "3. `pkg.low`, `pkg` — the bottom\n\n## Next\n\n4. `pkg.stray` — not a layer\n")
    assert layers == [("pkg.top",), ("pkg.mid", "pkg.peer"), ("pkg.low", "pkg")]
    modules = module_files(pkg, "pkg")
    assert layer_violations(import_graph(modules, type_checking=True), layers) == [
        "pkg.low.x -> pkg.mid", "pkg.mid.b -> pkg.top.a", "pkg.mid.c -> pkg.peer", "pkg.stray: in no layer"]
    assert "pkg.low.x -> pkg.mid" not in layer_violations(import_graph(modules), layers)
