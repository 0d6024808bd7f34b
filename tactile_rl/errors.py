"""Errors the user can fix, shared by every layer: the bottom of the layer order
(``docs/architecture.md``, Layers), so any module may raise them without importing a layer
above its own. ``cli.main`` prints each as one line and exits 2.
"""

from __future__ import annotations


class TrlError(Exception):
    """An error the user can fix: ``cli.main`` prints it as one line, ``error: <message>``, and
    exits 2 (``--debug``: the traceback too, the same line and code). Every domain error derives
    from it, beside the built-in error it also is (a ``ValueError``, a ``RuntimeError``), so a
    new one never touches the CLI. The message says what is wrong and how to fix it."""


class SpecError(TrlError, ValueError):
    """The registry is malformed or a request names something it does not hold (also: a
    report option set to a value it does not take: ``trl report … --option smoothing=leading``)."""
