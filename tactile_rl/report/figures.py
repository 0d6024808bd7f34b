"""Figure files: one matplotlib backend for the whole process and one way to save a figure.

Family report modules draw on an ``Axes`` and hand the finished figure to
:func:`save_figure`, which stamps the provenance line every figure must carry, lays the
figure out, writes it and closes it. This module imports nothing of the project, so a
family may use it without reaching the store.
"""

from __future__ import annotations

import functools
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FIGURE_FORMATS = ("png", "pdf", "svg")

Rect = tuple[float, float, float, float]
BELOW_STAMP: Rect = (0.0, 0.03, 1.0, 1.0)
"""``tight_layout`` rectangle (left, bottom, right, top, figure fractions) that leaves the
bottom 3 % to the provenance stamp."""


@functools.cache
def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the file-only Agg backend, selected once per process.

    Reports run in terminals, CI and worker processes without a display; choosing the
    backend before pyplot loads keeps matplotlib from probing for one.

    Example::

        plt = pyplot()
        fig, ax = plt.subplots(figsize=(5, 3.5))
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def stamp(fig: Figure, provenance: str) -> None:
    """Write ``provenance`` (``experiments … · budget … · seeds … · store …``) small and
    grey in the figure's bottom-left corner."""
    fig.text(0.01, 0.005, provenance, fontsize=6, color="0.4", ha="left", va="bottom")


def figure_metadata(fmt: str, provenance: str) -> dict[str, str]:
    """The file's own metadata for a figure in ``fmt``: the provenance line as its
    description (PNG ``Description``, PDF ``Subject``, SVG ``Description``), so the file
    says where it came from even when cropped; the store in it is already masked."""
    if fmt == "pdf":
        return {"Subject": provenance}
    if fmt in ("png", "svg"):
        return {"Description": provenance}
    return {}


def save_figure(fig: Figure, path: Path, provenance: str, *, layout: Rect | None = BELOW_STAMP) -> Path:
    """Stamp ``provenance`` on ``fig``, lay it out, write it to ``path`` and close it.

    ``layout``: the ``tight_layout`` rectangle in figure fractions; the default keeps the
    bottom strip free for the stamp; ``None`` keeps the figure's own layout (figures with
    colour bars placed by hand). The file format follows ``path``'s suffix (one of
    :data:`FIGURE_FORMATS`). Returns ``path``.

    Example::

        fig, ax = pyplot().subplots()
        plot_cumulative(ax, curves)
        written.append(save_figure(fig, out_dir / f"contour_fig8_{budget}.{fmt}",
                                   part.provenance(EXPERIMENTS)))
    """
    stamp(fig, provenance)
    if layout is not None:
        fig.tight_layout(rect=layout)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, metadata=figure_metadata(path.suffix.lstrip(".").lower(), provenance))
    pyplot().close(fig)
    return path
