"""Study families. Each subpackage defines ``FAMILY`` (see :mod:`tactile_rl.families.base`).

Subpackage ``__init__`` modules stay import-light (no torch, mujoco or pybullet at
import time) so that ``trl list`` and registry validation are instant.

Researchers plug in a family of their own without editing this package, in either of
two ways (each names a module defining ``FAMILY``, or ``module:attribute`` naming the
family object itself):

- a package entry point in the group ``tactile_rl.families``, declared by the plug-in's
  own package (``pyproject.toml``)::

      [project.entry-points."tactile_rl.families"]
      mystudy = "my_pkg.my_family"

- the environment variable ``TRL_FAMILY_MODULES="mystudy=my_pkg.my_family"``
  (comma-separated ``name=module`` pairs); worker processes inherit it.

Built-in names win over plug-ins, and the variable wins over entry points of the same
name. Every family is checked against :class:`~tactile_rl.families.base.FamilyContract`
when it is loaded; a plug-in that does not meet it raises a ``FamilyError`` naming what
is wrong.
"""

from __future__ import annotations

import functools
import importlib
import os
import sys
from collections.abc import Callable
from importlib.metadata import EntryPoint, entry_points
from types import ModuleType

from tactile_rl.families.base import FamilyContract, FamilyError, check_family

FAMILY_NAMES: tuple[str, ...] = ("contour", "tactile", "curricula")
PLUGIN_ENV = "TRL_FAMILY_MODULES"
ENTRY_POINT_GROUP = "tactile_rl.families"


def plugin_modules() -> dict[str, str]:
    """Family name → module path from ``TRL_FAMILY_MODULES``."""
    out: dict[str, str] = {}
    for item in os.environ.get(PLUGIN_ENV, "").split(","):
        if "=" in item:
            name, module = (part.strip() for part in item.split("=", 1))
            if name and module:
                out[name] = module
    return out


def entry_point_families() -> dict[str, EntryPoint]:
    """Family name → entry point, from installed packages' ``tactile_rl.families`` group.

    Read once per process and ``sys.path``: scanning every installed distribution costs
    about 20 ms, and registry validation asks dozens of times."""
    return dict(_entry_points(tuple(sys.path)))


@functools.lru_cache(maxsize=4)
def _entry_points(path: tuple[str, ...]) -> tuple[tuple[str, EntryPoint], ...]:
    found = sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: ep.name)
    return tuple((ep.name, ep) for ep in found)


def known_families() -> tuple[str, ...]:
    """Built-in families, then ``TRL_FAMILY_MODULES`` plug-ins, then entry-point plug-ins."""
    names = list(FAMILY_NAMES)
    for name in [*plugin_modules(), *entry_point_families()]:
        if name not in names:
            names.append(name)
    return tuple(names)


def get_family(name: str) -> FamilyContract:
    """The family called ``name``; ``KeyError`` naming the valid choices if there is none,
    ``FamilyError`` if a plug-in cannot be loaded or does not meet the contract."""
    if name in FAMILY_NAMES:
        return _family_of(importlib.import_module(f"tactile_rl.families.{name}"), name)
    plugins = plugin_modules()
    if name in plugins:
        source = f"{PLUGIN_ENV} entry {name}={plugins[name]}"
        return _family_of(_load(source, lambda: _import_target(plugins[name])), name, source)
    eps = entry_point_families()
    if name in eps:
        ep = eps[name]
        source = f"entry point {name} = {ep.value!r} (group {ENTRY_POINT_GROUP})"
        return _family_of(_load(source, ep.load), name, source)
    raise KeyError(f"unknown family {name!r}; expected one of {', '.join(known_families())}")


def _import_target(target: str) -> object:
    module_name, _, attr = target.partition(":")
    module = importlib.import_module(module_name)
    return getattr(module, attr) if attr else module


def _load(source: str, load: Callable[[], object]) -> object:
    try:
        return load()
    except (ImportError, AttributeError) as exc:
        raise FamilyError(f"{source} cannot be loaded: {type(exc).__name__}: {exc}") from None


def _family_of(loaded: object, name: str, source: str | None = None) -> FamilyContract:
    family = getattr(loaded, "FAMILY", None) if isinstance(loaded, ModuleType) else loaded
    if family is None:
        raise FamilyError(f"{source or name}: module {getattr(loaded, '__name__', loaded)} defines no FAMILY")
    try:
        return check_family(family, name)
    except FamilyError as exc:
        raise FamilyError(f"{source}: {exc}" if source else str(exc)) from None
