"""Draw the contour testbed's model for docs/contour.md: docs/img/contour_model.png.

    python studies/contour_model_figure.py [--out docs/img/contour_model.png]

Panels: (a) the bag's frame, a sampled zipper and the five moves; (b) the fingerpad: the
label bands and pad limits along the finger axis over the BioTac electrode layout, with
the contact line of a center-state contour; (c) one representative action's electrode
traces at 100 Hz (paper Fig. 6b); (d) fluid pressure at 100 Hz and 2,200 Hz (Fig. 6c–d);
(e) the classifier's 19-vector of that action (Fig. 6a). Everything is drawn from the
testbed's own functions and constants.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tactile_rl.families.contour import sensor  # noqa: E402
from tactile_rl.families.contour.testbed import (  # noqa: E402
    ACTIONS_DEG,
    HIGH_ABOVE_MM,
    LOW_AT_OR_BELOW_MM,
    MOVE_MM,
    PAD_DISTAL_MM,
    PAD_PROXIMAL_MM,
    ContourFollowingEnv,
    pressure_traces,
)


def draw(out: Path) -> Path:
    fig = plt.figure(figsize=(11, 7.2), dpi=90)
    grid = fig.add_gridspec(2, 3, height_ratios=[1.05, 1])

    # (a) the bag frame, a zipper, the moves
    ax = fig.add_subplot(grid[0, 0])
    env = ContourFollowingEnv("industrial_bag")
    env.reset(seed=5)
    trials = env._trials
    s = np.linspace(0, 180, 200)
    y = trials.contour_y(np.zeros(len(s), dtype=np.int64), s)
    ax.plot(-s, y, color="tab:blue", lw=2, label="zipper (rest shape)")
    x0, y0 = -40.0, float(trials.contour_y(np.zeros(1, dtype=np.int64), np.array([40.0]))[0])
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(ACTIONS_DEG)))
    for angle, color in zip(ACTIONS_DEG, colors, strict=True):
        th = np.deg2rad(angle)
        ax.annotate(
            "",
            xy=(x0 + 2.4 * MOVE_MM * np.cos(th), y0 + 2.4 * MOVE_MM * np.sin(th)),
            xytext=(x0, y0),
            arrowprops={"arrowstyle": "->", "color": color, "lw": 1.8},
        )
        ax.text(
            x0 + 2.9 * MOVE_MM * np.cos(th),
            y0 + 2.9 * MOVE_MM * np.sin(th),
            f"{angle}°",
            ha="center",
            va="center",
            fontsize=8,
            color=color,
        )
    ax.plot([x0], [y0], "o", color="k", ms=5)
    ax.annotate("", xy=(-150, -14), xytext=(-110, -14), arrowprops={"arrowstyle": "->"})
    ax.text(-130, -12, "closing: 180°", ha="center", fontsize=8)
    ax.text(x0 + 3, y0 + 3, "fingertip\n(points down)", fontsize=7)
    ax.set_xlim(-185, 5)
    ax.set_ylim(-22, 26)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y, up (mm)")
    ax.set_title("(a) bag frame, moves of 7.5 mm (arrows ×2.4)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")

    # (b) the pad: labels along the finger axis on the electrode layout
    ax = fig.add_subplot(grid[0, 1])
    st = sensor.sensor_state(0.0)

    def to_x(offset_mm: float) -> float:
        return float(sensor.contact_x_mm(st, np.array([offset_mm]))[0])

    bands = [
        (PAD_PROXIMAL_MM, HIGH_ABOVE_MM, "high", "tab:orange"),
        (HIGH_ABOVE_MM, LOW_AT_OR_BELOW_MM, "center", "tab:green"),
        (LOW_AT_OR_BELOW_MM, PAD_DISTAL_MM, "low", "tab:purple"),
    ]
    for hi, lo, name, color in bands:
        ax.axvspan(to_x(hi), to_x(lo), color=color, alpha=0.18)
        ax.text((to_x(hi) + to_x(lo)) / 2, 7.3, name, ha="center", fontsize=8, color=color)
    for off, txt in ((PAD_PROXIMAL_MM, "pad edge"), (PAD_DISTAL_MM, "pad edge (tip)")):
        ax.axvline(to_x(off), color="k", ls="--", lw=0.8)
        ax.text(to_x(off), -7.8, txt, ha="center", fontsize=7)
    ax.scatter(sensor.ELECTRODE_X_MM, sensor.ELECTRODE_Y_MM, s=40, c="k", zorder=3)
    for i, (ex, ey) in enumerate(zip(sensor.ELECTRODE_X_MM, sensor.ELECTRODE_Y_MM, strict=True)):
        ax.text(ex + 0.3, ey + 0.45, f"E{i + 1}", fontsize=6)
    xc = to_x(-1.25)
    ax.plot(
        [xc, xc], [-6.5, 6.5], color="tab:blue", lw=3, alpha=0.7, label="contour, offset −1.25 mm"
    )
    ax.axvline(to_x(0.0), color="gray", lw=0.6)
    ax.set_xlabel("core x along the finger (mm) → tip / distal")
    ax.set_ylabel("across (mm)")
    ax.set_ylim(-8.5, 8.5)
    ax.set_title("(b) fingerpad: offset bands over the 19 electrodes", fontsize=9)
    ax.legend(fontsize=7, loc="lower left")

    # (c)–(e) one representative action (Fig. 6)
    tr = pressure_traces(action=3, seed=3)
    ax = fig.add_subplot(grid[0, 2])
    ax.bar(np.arange(1, 20), tr["features"], color="tab:gray")
    ax.set_xticks(np.arange(1, 20, 2))
    ax.set_xlabel("electrode")
    ax.set_ylabel("normalised ‖post − baseline‖₂")
    ax.set_title(f"(c) classifier input, 225° move (offset {tr['offset_mm']:.1f} mm)", fontsize=9)

    ax = fig.add_subplot(grid[1, 0:2])
    el = tr["electrodes"]
    ax.plot(tr["t_100hz_s"], el - el[:10].mean(axis=0), lw=0.8)
    for t in (sensor.WINDOW_SAMPLES, sensor.ACTION_SAMPLES - sensor.WINDOW_SAMPLES):
        ax.axvline(t / sensor.SAMPLE_HZ, color="k", ls=":", lw=0.8)
    ax.text(0.0, ax.get_ylim()[1] * 0.9, "baseline\n100 ms", fontsize=7)
    ax.text(1.36, ax.get_ylim()[1] * 0.9, "last\n100 ms", fontsize=7)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("electrode − baseline (counts)")
    ax.set_title("(d) 19 electrode impedances at 100 Hz during the action", fontsize=9)

    ax = fig.add_subplot(grid[1, 2])
    ax.plot(tr["t_2200hz_s"], tr["pressure_ac"], lw=0.4, color="tab:red", label="2,200 Hz (AC)")
    ax.plot(
        tr["t_100hz_s"],
        tr["pressure_dc"] - tr["pressure_dc"][:10].mean(),
        lw=1.5,
        color="k",
        label="100 Hz (DC − baseline)",
    )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("fluid pressure (counts)")
    ax.set_title("(e) fluid pressure", fontsize=9)
    ax.legend(fontsize=7)

    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img/contour_model.png"))
    args = parser.parse_args()
    path = draw(args.out)
    print(f"wrote {path} ({path.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    main()
