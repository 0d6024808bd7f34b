"""Figure files for the report layer and scripts: the names of
:mod:`tactile_rl.families.figures`, re-exported.

The helpers live in the families' layer so that a family's ``figures.py`` draws its files
without importing upwards (``docs/architecture.md``, Layers); ``trl report figures`` and the
scripts keep importing them from here.
"""

from __future__ import annotations

from tactile_rl.families.figures import (
    BELOW_STAMP,
    COUNTED_AXES,
    FIGURE_FORMATS,
    Rect,
    figure_caption,
    figure_metadata,
    integer_ticks,
    pyplot,
    save_figure,
    stamp,
)

__all__ = ["BELOW_STAMP", "COUNTED_AXES", "FIGURE_FORMATS", "Rect", "figure_caption", "figure_metadata",
           "integer_ticks", "pyplot", "save_figure", "stamp"]
