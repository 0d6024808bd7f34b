"""Figure files: one matplotlib backend for the whole process and one way to save a figure.

Family figure modules (``families/<name>/figures.py``, ``analyses.py``) draw on an ``Axes``
and hand the finished figure to :func:`save_figure`, which stamps the provenance line every
figure must carry, lays the figure out, writes it and closes it. It lives in the families'
layer (``docs/architecture.md``, Layers) and imports nothing of the project, so every family
uses it without importing upwards; :mod:`tactile_rl.report.figures` re-exports it for the
report layer and scripts.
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


def figure_metadata(fmt: str, provenance: str, caption: str = "") -> dict[str, str]:
    """The file's own metadata for a figure in ``fmt``: the provenance line as its
    description (PNG ``Description``, PDF ``Subject``, SVG ``Description``), so the file
    says where it came from even when cropped; the store in it is already masked. A
    ``caption`` goes in as its ``Title`` (``trl report html`` prints it under the image)."""
    title = {"Title": caption} if caption else {}
    if fmt == "pdf":
        return {"Subject": provenance, **title}
    if fmt in ("png", "svg"):
        return {"Description": provenance, **title}
    return {}


COUNTED_AXES = ("epoch", "actions", "context arrivals", "timesteps", "cumulative timesteps", "electrode")
"""x-axis labels (their beginnings) of quantities counted in whole numbers: :func:`save_figure`
gives them integer ticks (no epoch 1.2, 1.4, … on a two-epoch run)."""


def integer_ticks(fig: Figure) -> None:
    """Integer ticks on every x axis of ``fig`` labelled as a count (:data:`COUNTED_AXES`)
    that still has matplotlib's automatic ticks (a family's own locator is kept)."""
    from matplotlib.ticker import AutoLocator, MaxNLocator

    for ax in fig.axes:
        label = ax.get_xlabel().lower()
        if label.startswith(COUNTED_AXES) and type(ax.xaxis.get_major_locator()) is AutoLocator:
            ax.xaxis.set_major_locator(MaxNLocator(nbins="auto", steps=[1, 2, 2.5, 5, 10], integer=True))


def figure_caption(fig: Figure) -> str:
    """The caption a figure carries on itself: its title (``suptitle``) and the figure-level
    texts (caption lines; a title drawn as text, wrapped over lines, joined again), in the
    order drawn, one line; else the titles of its axes, ``; ``-joined. Read before the
    provenance stamp is added."""
    parts: list[str] = []
    suptitle = getattr(fig, "_suptitle", None)
    if suptitle is not None and suptitle.get_text():
        parts.append(suptitle.get_text())
    parts += [t.get_text() for t in fig.texts if t is not suptitle and t.get_text()]
    if not parts:
        parts = ["; ".join(ax.get_title() for ax in fig.axes if ax.get_visible() and ax.get_title())]
    return " ".join(" ".join(parts).split())


def save_figure(fig: Figure, path: Path, provenance: str, *, layout: Rect | None = BELOW_STAMP,
                caption: str | None = None) -> Path:
    """Stamp ``provenance`` on ``fig``, lay it out, write it to ``path`` and close it.

    ``layout``: the ``tight_layout`` rectangle in figure fractions; the default keeps the
    bottom strip free for the stamp; ``None`` keeps the figure's own layout (figures with
    colour bars placed by hand). Axes of counts get integer ticks (:func:`integer_ticks`).
    The file format follows ``path``'s suffix (one of
    :data:`FIGURE_FORMATS`). ``caption``: the caption written into the file's metadata
    (``Title``); None: the one drawn on the figure (:func:`figure_caption`). Returns ``path``.

    Example::

        fig, ax = pyplot().subplots()
        plot_cumulative(ax, curves)
        written.append(save_figure(fig, out_dir / f"contour_fig8_{budget}.{fmt}",
                                   part.provenance(EXPERIMENTS)))
    """
    caption = figure_caption(fig) if caption is None else caption
    integer_ticks(fig)
    stamp(fig, provenance)
    if layout is not None:
        fig.tight_layout(rect=layout)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, metadata=figure_metadata(path.suffix.lstrip(".").lower(), provenance, caption))
    pyplot().close(fig)
    return path
