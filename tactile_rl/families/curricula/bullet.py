"""PyBullet, imported once with its build-time line silenced.

PyBullet's C extension prints "pybullet build time: …" on the process's stderr when it is
imported, which every curricula command would then show; it says nothing a user needs. The
line is written below Python, so it is silenced at the file descriptor, for the import only.
Every module of the family imports ``pb`` from here.
"""

from __future__ import annotations

import os
import sys
from types import ModuleType


def _import_quietly() -> ModuleType:
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 2)
        finally:
            os.close(devnull)
        import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


pb = _import_quietly()
