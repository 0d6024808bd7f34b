"""Load a file of ``scripts/`` or ``studies/`` as a module, for tests of the commands that live
there (the peer run, the one-off studies)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"
STUDIES = ROOT / "studies"


def _load(folder: Path, name: str) -> ModuleType:
    """``<folder>/<name>.py`` imported as the module ``name`` (not a package: these run as
    files), registered in ``sys.modules`` as dataclasses need; the folder goes on ``sys.path``
    for a file that imports its neighbour, as it does when run."""
    if str(folder) not in sys.path:
        sys.path.append(str(folder))
    spec = importlib.util.spec_from_file_location(name, folder / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def load_script(name: str) -> ModuleType:
    """``scripts/<name>.py`` as a module."""
    return _load(SCRIPTS, name)


def load_study(name: str) -> ModuleType:
    """``studies/<name>.py`` as a module."""
    return _load(STUDIES, name)
