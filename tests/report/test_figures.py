"""Figure files: the caption and provenance in their metadata, integer ticks on axes of counts."""

from __future__ import annotations

from pathlib import Path

from tactile_rl.report.figures import figure_caption, pyplot, save_figure

PROVENANCE = "experiments E1 · budget tiny · seeds 0 · store sqlite:///r.db"


def test_the_caption_drawn_on_a_figure_goes_into_its_file_beside_the_provenance(tmp_path: Path) -> None:
    from PIL import Image

    fig, ax = pyplot().subplots()
    ax.plot([1, 2], [0.0, 1.0])
    fig.suptitle("Fig. 4 — median test success")
    fig.text(0.5, 0.9, "IQR shaded; curves median-smoothed")
    assert figure_caption(fig) == "Fig. 4 — median test success IQR shaded; curves median-smoothed"
    path = save_figure(fig, tmp_path / "f.png", PROVENANCE)
    text = Image.open(path).text  # type: ignore[attr-defined]
    assert text["Title"] == "Fig. 4 — median test success IQR shaded; curves median-smoothed"
    assert text["Description"] == PROVENANCE

    fig, ax = pyplot().subplots()
    ax.set_title("Fig. 8 — cumulative reward")  # no suptitle, no texts: the axes' titles
    assert figure_caption(fig) == "Fig. 8 — cumulative reward"
    svg = save_figure(fig, tmp_path / "f.svg", PROVENANCE, caption="given").read_text()
    assert "<dc:title>given</dc:title>" in svg


def test_epoch_axes_get_integer_ticks_and_a_family_s_own_locator_is_kept(tmp_path: Path) -> None:
    from matplotlib.ticker import FixedLocator

    fig, (epochs, seconds, own) = pyplot().subplots(1, 3)
    for ax, label in ((epochs, "epoch"), (seconds, "training CPU time (s)"), (own, "epoch (of 300)")):
        ax.plot([1, 2], [0.0, 1.0])
        ax.set_xlabel(label)
    own.xaxis.set_major_locator(FixedLocator([1.0, 1.5, 2.0]))
    save_figure(fig, tmp_path / "ticks.png", PROVENANCE)
    assert all(float(t).is_integer() for t in epochs.get_xticks())  # two epochs: 1, 2, not 1.2, 1.4 …
    assert not all(float(t).is_integer() for t in seconds.get_xticks())
    assert list(own.get_xticks()) == [1.0, 1.5, 2.0]
