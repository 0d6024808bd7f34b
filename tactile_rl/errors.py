"""Errors the user can fix, shared by every layer: the bottom of the layer order
(``docs/architecture.md``, Layers), so any module may raise them without importing a layer
above its own. ``cli.main`` prints each as one line and exits 2.
"""

from __future__ import annotations


class SpecError(ValueError):
    """The registry is malformed or a request names something it does not hold (also: a
    report option set to a value it does not take: ``trl report … --option smoothing=leading``)."""
