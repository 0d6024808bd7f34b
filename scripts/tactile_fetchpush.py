"""The agent check of the tactile study (issue 15 part 1): our DDPG + HER on FetchPush.

The runs are the registry experiment ``fetchpush`` (``experiments.toml``): E1 on
Gymnasium-Robotics ``FetchPush-v4`` (T = 50, γ = 0.98) at the paper's per-epoch settings,
19 workers × 2 rollouts × 50 cycles, 40 batches of 19 × 256 per cycle, 380 test episodes
per epoch, 20 epochs at ``paper``. They are queued and run by the runner, which resumes
each from its last epoch's checkpoint after an interruption::

    trl queue fetchpush --budget paper --seeds 3
    OMP_NUM_THREADS=1 trl worker --workers 2

This script only reads what they stored, whatever their status (so a measurement still
under way can be drawn as it stands), and writes:

- ``--csv``: one row per run and epoch — ``run_id, seed, budget, status, epoch`` (epochs
  trained, the stored step + 1), ``test_success_rate``, ``epoch_cpu_s`` and ``epoch_wall_s``
  (``time/epoch_cpu_s``, ``time/epoch_s``: training, the epoch's test episodes and nothing
  else; CPU of the run's own process, so with ``vec_env = "subproc"`` the env processes'
  CPU is not in it) and their running sums ``cpu_s``, ``wall_s`` (empty where a run did not
  log them);
- ``--figure``: test success against epochs and against CPU-hours, the median over the
  seeds that reached each epoch (the legend gives how many, epoch by epoch) with the seeds'
  min–max band where at least two seeds did (none for one seed), beside the reference
  points;
- on stdout: the median per epoch and the first epoch (and CPU-hours) at which the median
  reaches 0.5 and 0.9.

``--peer-csv`` (default ``docs/results/tactile-fetchpush-sb3.csv``, where it exists): the
epochs of SB3's own DDPG + HER at the same layout, written by
``scripts/tactile_fetchpush_sb3.py``; drawn beside ours the same way (median over its seeds,
min–max band where ≥ 2 seeds) and given columns of their own in the table.

``--from-csv PATH``: read our epochs from a CSV this script wrote earlier (e.g. the committed
``docs/results/tactile-fetchpush.csv``) instead of a store, and redraw the figure and the table
from it; no store is opened and ``--csv`` is not written. The CSV holds no settings, so the
axes' episode counts come from the registry's settings of ``--experiment`` at the CSV's budget
(``experiments.toml``).

Reference points: the only published values of this layout we could read here, a
maintainer's run of baselines' HER in openai/baselines issue #591 (``FetchPush-v1``,
``--num_cpu 19``, one seed; ``paper.FETCHPUSH_BASELINES_591``, baselines' epochs counted
from 0 and drawn at epochs trained, its epoch 8 at our 9). That run's time is not
published, so on the CPU-hours axis its points sit at our own median CPU-hours of the same
epoch. Plappert et al. 2018 (arXiv 1802.09464), the technical report that introduced these
environments, plots DDPG + HER median test success on FetchPush against epochs; its values
are not available on this machine (no copy of the report or of its data), so they are
neither plotted nor guessed.

    python scripts/tactile_fetchpush.py --db sqlite:///results.db \\
        --csv docs/results/tactile-fetchpush.csv --figure docs/img/tactile_fetchpush.png
    python scripts/tactile_fetchpush.py --from-csv docs/results/tactile-fetchpush.csv \\
        --figure docs/img/tactile_fetchpush.png        # the committed figure, from the committed CSVs
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from tactile_rl.families.base import ReportData
from tactile_rl.families.tactile import paper
from tactile_rl.report.figures import pyplot, save_figure
from tactile_rl.store import Store, display_url

if TYPE_CHECKING:
    from matplotlib.axes import Axes

EXPERIMENT = "fetchpush"
TASK = "FetchPush"
SUCCESS, CPU, WALL = "test/success_rate", "time/epoch_cpu_s", "time/epoch_s"
KEYS = (SUCCESS, CPU, WALL)
"""What the script reads of each run (``agent.train`` logs them after every epoch)."""
COLUMNS = ["run_id", "seed", "budget", "status", "epoch", "test_success_rate", "epoch_cpu_s",
           "epoch_wall_s", "cpu_s", "wall_s"]
"""The CSV's columns."""
PEER_CSV = Path("docs/results/tactile-fetchpush-sb3.csv")
"""Where ``scripts/tactile_fetchpush_sb3.py`` writes SB3's epochs by default."""
LEVELS = (0.5, 0.9)
"""The median test success levels whose first epoch is reported (issue 15's closing note)."""
REFERENCE_LABEL = "baselines HER (openai/baselines#591)"
PEER_LABEL = "SB3 DDPG + HerReplayBuffer"
PEER_COLUMNS = ["implementation", "seed", "epoch", "test_success_rate", "epoch_cpu_s", "epoch_wall_s",
                "cpu_s", "wall_s"]
"""The columns of ``scripts/tactile_fetchpush_sb3.py``'s CSV."""


def read_runs(store: Store, experiment: str = EXPERIMENT,
              budget: str | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The runs of ``experiment`` on FetchPush in ``store`` (any status) and their metrics
    of :data:`KEYS`. ``budget`` None: the store must hold one budget of them, else
    ``ValueError`` naming those it holds."""
    runs = store.runs_frame(family="tactile")
    runs = runs[(runs["experiment"] == experiment) & (runs["task"] == TASK)]
    budgets = sorted(str(b) for b in runs["budget"].unique())
    if budget is None and len(budgets) > 1:
        raise ValueError(f"{experiment} has runs at budgets {', '.join(budgets)}; name one with --budget")
    if budget is not None:
        runs = runs[runs["budget"] == budget]
    runs = runs.reset_index(drop=True)
    metrics = store.metrics_frame([int(i) for i in runs["run_id"]], keys=list(KEYS))
    return runs, metrics


def epochs_frame(runs: pd.DataFrame, metrics: pd.DataFrame) -> pd.DataFrame:
    """One row per run and epoch, :data:`COLUMNS`: ``epoch`` counts epochs trained (step + 1);
    ``cpu_s`` / ``wall_s`` are the running sums of the per-epoch seconds (nan from the first
    epoch a run did not time). Sorted by seed, then epoch."""
    if metrics.empty:
        return pd.DataFrame(columns=COLUMNS)
    frame = metrics.assign(key=metrics["key"].astype(str))
    wide = frame.pivot_table(index=["run_id", "step"], columns="key", values="value",
                             aggfunc="last").reset_index()
    for key in KEYS:
        if key not in wide:
            wide[key] = np.nan
    wide = wide.merge(runs[["run_id", "seed", "budget", "status"]], on="run_id")
    wide = wide.rename(columns={SUCCESS: "test_success_rate", CPU: "epoch_cpu_s", WALL: "epoch_wall_s"})
    wide["epoch"] = wide["step"].astype(int) + 1
    wide = wide.sort_values(["seed", "run_id", "epoch"]).reset_index(drop=True)
    by_run = wide.groupby("run_id")
    # cumsum skips nan; a run that stops timing must not look cheaper from then on
    wide["cpu_s"] = by_run["epoch_cpu_s"].cumsum().where(by_run["epoch_cpu_s"].transform(
        lambda s: s.isna().cumsum() == 0))
    wide["wall_s"] = by_run["epoch_wall_s"].cumsum().where(by_run["epoch_wall_s"].transform(
        lambda s: s.isna().cumsum() == 0))
    wide["status"] = wide["status"].astype(str)
    return wide[COLUMNS]


def median_band(epochs: pd.DataFrame) -> pd.DataFrame:
    """Per epoch, over the seeds that reached it: ``seeds``, test success ``median``, ``low``
    and ``high`` (the seeds' min and max), and ``cpu_hours`` (the median of the seeds'
    cumulative CPU-hours at that epoch)."""
    grouped = epochs.groupby("epoch")
    success = grouped["test_success_rate"]
    return pd.DataFrame({
        "seeds": grouped["seed"].nunique(),
        "median": success.median(), "low": success.min(), "high": success.max(),
        "cpu_hours": grouped["cpu_s"].median() / 3600.0,
    }).reset_index()


def first_reaching(band: pd.DataFrame, level: float) -> tuple[float, float]:
    """``(epoch, cpu_hours)`` of the first epoch whose median is ≥ ``level``; nan, nan if none."""
    hit = band[band["median"] >= level]
    if hit.empty:
        return math.nan, math.nan
    row = hit.iloc[0]
    return float(row["epoch"]), float(row["cpu_hours"])


def read_peer(path: Path) -> pd.DataFrame:
    """The epochs of ``scripts/tactile_fetchpush_sb3.py``'s CSV at ``path``; ``ValueError``
    naming the missing columns if it is not one."""
    frame = pd.read_csv(path)
    missing = [c for c in PEER_COLUMNS if c not in frame]
    if missing:
        raise ValueError(f"{path} is not a CSV of scripts/tactile_fetchpush_sb3.py (no {', '.join(missing)})")
    return frame.sort_values(["seed", "epoch"]).reset_index(drop=True)


def read_epochs(path: Path) -> pd.DataFrame:
    """Our epochs from a CSV this script wrote (:data:`COLUMNS`), sorted as
    :func:`epochs_frame` sorts them; ``ValueError`` naming the missing columns if it is not one."""
    frame = pd.read_csv(path)
    missing = [c for c in COLUMNS if c not in frame]
    if missing:
        raise ValueError(f"{path} is not a CSV of scripts/tactile_fetchpush.py (no {', '.join(missing)})")
    frame = frame[COLUMNS].sort_values(["seed", "run_id", "epoch"]).reset_index(drop=True)
    frame["status"] = frame["status"].astype(str)
    frame["budget"] = frame["budget"].astype(str)
    return frame


def runs_from_epochs(epochs: pd.DataFrame, experiment: str = EXPERIMENT,
                     registry: str | Path | None = None) -> pd.DataFrame:
    """The runs of a CSV's epochs, one row each as :func:`read_runs` gives them (``run_id,
    experiment, task, seed, budget, status, settings``); ``settings`` are the registry's for
    ``experiment`` on FetchPush at the run's budget, the CSV holding none."""
    from tactile_rl.specs import default_registry_path, load_registry, settings_to_json

    reg = load_registry(default_registry_path(registry))
    if experiment not in reg.experiments:
        raise ValueError(f"the registry {reg.path} has no experiment {experiment!r}")
    spec = reg.experiments[experiment]
    runs = epochs.groupby("run_id", sort=True).last().reset_index()[["run_id", "seed", "budget", "status"]]
    settings = {b: settings_to_json(reg.resolve_settings(spec, TASK, b)) for b in runs["budget"].unique()}
    return runs.assign(experiment=experiment, task=TASK, settings=[settings[b] for b in runs["budget"]])


def reference_points() -> pd.DataFrame:
    """The baselines run's points at epochs trained: ``epoch, success`` (baselines' epoch + 1)."""
    items = sorted(paper.FETCHPUSH_BASELINES_591.items())
    return pd.DataFrame({"epoch": [e + 1 for e, _ in items], "success": [v for _, v in items]})


def layout_words(runs: pd.DataFrame) -> tuple[str, str]:
    """How the axes name an epoch's episodes, from the runs' stored settings: ``("1,900
    training episodes", "380 test episodes")`` at ``paper``; empty where the runs differ."""
    def count(settings: dict[str, float], per: str) -> int:
        return int(settings["workers"] * settings["rollouts_per_worker"] * settings[per])

    words = []
    for per, what in (("cycles", "training"), ("test_rollouts", "test")):
        counts = {count(dict(s), per) for s in runs["settings"]}
        n = counts.pop() if len(counts) == 1 else 0
        words.append(f"{n:,} {what} episode{'s' if n != 1 else ''}" if n else "")
    return words[0], words[1]


def _spans(band: pd.DataFrame) -> list[tuple[int, int, int]]:
    """``(seeds, first epoch, last epoch)`` of each run of consecutive epochs with one count."""
    spans: list[tuple[int, int, int]] = []
    for epoch, n in zip(band["epoch"].astype(int), band["seeds"].astype(int), strict=True):
        if spans and spans[-1][0] == n and spans[-1][2] == epoch - 1:
            spans[-1] = (n, spans[-1][1], epoch)
        else:
            spans.append((n, epoch, epoch))
    return spans


def seed_spans(band: pd.DataFrame) -> str:
    """How many seeds each epoch's median has, as spans: ``3 seeds at epochs 1–3, 2 at epochs
    4–10, 1 at epochs 11–12`` (runs still under way have fewer epochs)."""
    spans = _spans(band)
    parts = [f"{n} at epoch{'s' if a != b else ''} {a}" + (f"–{b}" if a != b else "") for n, a, b in spans]
    if parts:
        parts[0] = parts[0].replace(" at", f" seed{'s' if spans[0][0] != 1 else ''} at", 1)
    return ", ".join(parts) or "no seeds"


def seed_counts(band: pd.DataFrame) -> str:
    """:func:`seed_spans` in the legend's fewer words: ``3 at epochs 1–10, 2 at 11–12, 1 at 13``."""
    parts = [f"{n} at {a}" + (f"–{b}" if a != b else "") for n, a, b in _spans(band)]
    if parts:
        parts[0] = parts[0].replace(" at ", " at epochs " if "–" in parts[0] else " at epoch ", 1)
    return ", ".join(parts) or "no seeds"


def curve_labels(name: str, band: pd.DataFrame) -> tuple[str, str | None]:
    """The legend's words for one curve of :func:`median_band`: the line's, giving how many
    seeds each epoch's point has (:func:`seed_spans` where the count changes), and the band's,
    None where no epoch has two seeds (a min–max of one seed is no range)."""
    counts = sorted({int(n) for n in band["seeds"]})
    if counts == [1]:
        line = f"{name}: 1 seed"
    elif len(counts) == 1:
        line = f"{name}: median over {counts[0]} seeds"
    else:
        line = f"{name}: median over the seeds at each epoch\n({seed_counts(band)})"
    has_band = bool((band["seeds"] >= 2).any())
    return line, (f"{name}: the seeds' min–max" + ("" if min(counts) >= 2 else " (where ≥ 2 seeds)")
                  if has_band else None)


def plot_success(ax_epochs: Axes, ax_cpu: Axes, band: pd.DataFrame, reference: pd.DataFrame,
                 layout: tuple[str, str] = ("", ""), peer: pd.DataFrame | None = None) -> None:
    """Our median against epochs (``ax_epochs``) and CPU-hours (``ax_cpu``), with the seeds'
    min–max band over the epochs that at least two seeds reached, and the reference points; on
    the CPU axis they sit at our CPU-hours of their epoch. ``layout``: how an epoch's training
    and test episodes are named on the axes. ``peer``: SB3's band (:func:`median_band` of
    :func:`read_peer`), drawn the same way (no band for a single seed)."""
    curves = [(band, "ours", "tab:blue", "o-")]
    if peer is not None and len(peer):
        curves.append((peer, PEER_LABEL, "tab:orange", "s--"))
    for ax, x in ((ax_epochs, "epoch"), (ax_cpu, "cpu_hours")):
        for frame, name, color, style in curves:
            line, band_label = curve_labels(name, frame)
            if band_label is not None:
                ax.fill_between(frame[x], frame["low"], frame["high"], where=(frame["seeds"] >= 2).to_numpy(),
                                color=color, alpha=0.2, label=band_label, lw=0)
            ax.plot(frame[x], frame["median"], style, color=color, ms=3, label=line)
    ax_epochs.plot(reference["epoch"], reference["success"], "*", color="black", ms=10,
                   ls="none", label=REFERENCE_LABEL)
    at_ours = reference.merge(band[["epoch", "cpu_hours"]], on="epoch").dropna()
    if len(at_ours):
        ax_cpu.plot(at_ours["cpu_hours"], at_ours["success"], "*", color="black", ms=10, ls="none",
                    label=f"{REFERENCE_LABEL}, at our CPU-hours")
    training, test = layout
    ax_epochs.set_xlabel("epochs trained" + (f" ({training} each)" if training else ""), fontsize=8)
    ax_cpu.set_xlabel("cumulative CPU-hours of the run's process (training and test)", fontsize=8)
    for ax in (ax_epochs, ax_cpu):
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel("test success rate" + (f" ({test} per epoch)" if test else ""), fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="upper left")


CAPTION = ("★ openai/baselines#591: a maintainer's run of baselines' HER on FetchPush-v1, 19 MPI workers, "
           "one seed, at epochs trained (its epoch 8 at our 9); on the right at our median CPU-hours of the same "
           "epoch, its time not being published. Plappert et al. 2018's FetchPush curve: its values are not "
           "available here, not plotted.")


def write_figure(band: pd.DataFrame, provenance: str, out: Path, what: str,
                 layout: tuple[str, str] = ("", ""), peer: pd.DataFrame | None = None) -> Path:
    """The figure of :func:`plot_success`; ``what`` names the runs in the title
    (``"fetchpush, budget paper"``); ``peer``: SB3's band, if any."""
    from matplotlib.ticker import MaxNLocator

    plt = pyplot()
    fig, (ax_epochs, ax_cpu) = plt.subplots(1, 2, figsize=(10, 5.0))
    plot_success(ax_epochs, ax_cpu, band, reference_points(), layout, peer)
    ax_cpu.xaxis.set_major_locator(MaxNLocator(6))
    ax_epochs.xaxis.set_major_locator(MaxNLocator(8, integer=True))
    with_peer = peer is not None and len(peer)
    title = (f"FetchPush-v4 ({what}): our median test success across seeds (band: min–max where ≥ 2 seeds) "
             "against epochs and CPU-hours, beside baselines' HER"
             + (" and SB3's DDPG + HER without baselines' additions at the same layout" if with_peer else ""))
    fig.suptitle(textwrap.fill(title, 130), fontsize=9)
    caption = f"Ours: the median of {seed_spans(band)}; the band where ≥ 2 seeds."
    if with_peer:
        caption += (f" SB3's DDPG + HerReplayBuffer without baselines' additions (scripts/tactile_fetchpush_sb3.py, "
                    f"its CSV): {seed_spans(peer)}; what it leaves out (random actions, action-L2 term, target "
                    "clip, per-cycle target updates, baselines' normaliser, per-worker buffers and relabelling) "
                    "is listed in that script.")
    caption += f" {CAPTION}"
    fig.text(0.5, 0.04, textwrap.fill(caption, 160), fontsize=6.5, ha="center", va="bottom")
    return save_figure(fig, out, provenance, layout=(0.0, 0.15, 1.0, 1.0))


def provenance(runs: pd.DataFrame, source: str, kind: str = "store") -> str:
    """The report's provenance line (``ReportData.provenance``: experiments, budget, seeds,
    store and unfinished runs) and this script's name; ``kind`` ``"CSV"``: ``source`` is the
    CSV the epochs were read from, named as such instead of as a store."""
    data = ReportData(runs=runs, metrics=pd.DataFrame(), artifacts=pd.DataFrame(), source=source)
    text = data.provenance()
    if kind != "store":
        text = text.replace(f" · store {source}", f" · {kind} {source}", 1)
    return f"{text} · scripts/tactile_fetchpush.py"


def markdown(band: pd.DataFrame, peer: pd.DataFrame | None = None) -> str:
    """The median per epoch beside the reference (and SB3's median, seeds and CPU-hours where
    ``peer`` is given), as a markdown table."""
    reference = dict(zip(reference_points()["epoch"], reference_points()["success"], strict=True))
    head = "| epoch | seeds | median test success | min | max | CPU-hours (median) | baselines #591 |"
    rule = "|---:|---:|---:|---:|---:|---:|---:|"
    peers = {} if peer is None else {int(r.epoch): r for r in peer.itertuples(index=False)}
    if peer is not None:
        head += " SB3 median | SB3 seeds | SB3 CPU-hours |"
        rule += "---:|---:|---:|"
    lines = [head, rule]
    for row in band.itertuples(index=False):
        ref = reference.get(int(row.epoch))
        line = (f"| {int(row.epoch)} | {int(row.seeds)} | {row.median:.3f} | {row.low:.3f} | "
                f"{row.high:.3f} | {row.cpu_hours:.2f} | {'' if ref is None else f'{ref:.3f}'} |")
        if peer is not None:
            other = peers.get(int(row.epoch))
            line += ("  |  |  |" if other is None else
                     f" {other.median:.3f} | {int(other.seeds)} | {other.cpu_hours:.2f} |")
        lines.append(line)
    return "\n".join(lines)


def default_db() -> str:
    """``trl``'s own default: ``TRL_DB``, else ``sqlite:///results.db``."""
    return os.environ.get("TRL_DB") or "sqlite:///results.db"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--db", default=default_db(), help="store URL (default: $TRL_DB or sqlite:///results.db)")
    parser.add_argument("--csv", type=Path, default=Path("docs/results/tactile-fetchpush.csv"))
    parser.add_argument("--figure", type=Path, default=Path("docs/img/tactile_fetchpush.png"))
    parser.add_argument("--experiment", default=EXPERIMENT, help="registry id of the runs (default: fetchpush)")
    parser.add_argument("--budget", default=None, help="the budget to read (default: the one the runs have)")
    parser.add_argument("--peer-csv", type=Path, default=PEER_CSV,
                        help="SB3's epochs from scripts/tactile_fetchpush_sb3.py (default: drawn where it exists)")
    parser.add_argument("--no-peer", action="store_true", help="draw ours and baselines' points only")
    parser.add_argument("--from-csv", type=Path, default=None,
                        help="read our epochs from a CSV this script wrote (e.g. docs/results/tactile-fetchpush.csv) "
                             "instead of --db; --csv is then not written")
    args = parser.parse_args(argv)
    peer = None
    if args.no_peer:
        pass
    elif args.peer_csv.exists():
        try:
            peer = median_band(read_peer(args.peer_csv))
        except ValueError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
    elif args.peer_csv != PEER_CSV:
        print(f"error: no such file {args.peer_csv}; run scripts/tactile_fetchpush_sb3.py first or leave "
              "--peer-csv out", file=sys.stderr)
        return 2
    if args.from_csv is not None:
        try:
            epochs = read_epochs(args.from_csv)
            if args.budget is not None:
                epochs = epochs[epochs["budget"] == args.budget].reset_index(drop=True)
            runs = runs_from_epochs(epochs, args.experiment)
        except (OSError, ValueError) as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        if epochs.empty:
            print(f"error: {args.from_csv} holds no epochs" + (f" at budget {args.budget}" if args.budget else ""),
                  file=sys.stderr)
            return 2
        source, kind = str(args.from_csv), "CSV"
    else:
        store = Store.open_existing(args.db)
        if store is None:
            print(f"error: no trl store at {display_url(args.db)}", file=sys.stderr)
            return 2
        try:
            runs, metrics = read_runs(store, args.experiment, args.budget)
        except ValueError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        finally:
            store.close()
        epochs = epochs_frame(runs, metrics)
        if epochs.empty:
            print(f"error: {display_url(args.db)} holds no epochs of {args.experiment} on {TASK} yet", file=sys.stderr)
            return 2
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        epochs.to_csv(args.csv, index=False)
        source, kind = display_url(args.db), "store"
    band = median_band(epochs)
    print(markdown(band, peer))
    for name, frame in (("ours", band), ("SB3", peer)):
        for level in LEVELS if frame is not None else ():
            epoch, hours = first_reaching(frame, level)
            reached = "not reached" if math.isnan(epoch) else f"epoch {epoch:.0f}, {hours:.2f} CPU-hours"
            print(f"{name}: median test success ≥ {level}: {reached}")
    if args.from_csv is None:
        print(f"wrote {args.csv}")
    what = f"{args.experiment}, budget {', '.join(sorted(set(epochs['budget'])))}"
    line = provenance(runs, source, kind) + ("" if peer is None else f" · SB3: {args.peer_csv}")
    written = write_figure(band, line, args.figure, what, layout_words(runs), peer)
    print(f"wrote {written}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
