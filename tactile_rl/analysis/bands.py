"""Per-step rows of runs and the median over the seeds that reached each step.

Pure functions on frames; no I/O. Runs still training have fewer steps than the others, so a
median "per epoch" is over a different number of seeds at the end of the curve than at its
start. These functions keep that count beside every value and say it in words:

* :func:`wide_steps` — a run's long metric rows (``run_id, step, key, value``) as one row per
  run and step, a column per key;
* :func:`running_sum` — a per-step cost (seconds) summed along each run, nan from the first
  step the run did not time (a run that stops timing must not look cheaper from then on);
* :func:`median_band` — per step, over the seeds that reached it: how many, the median, the
  seeds' min and max, and the median of a cumulative cost column;
* :func:`first_reaching` — the first step whose median reaches a level, and its cost;
* :func:`count_spans`, :func:`seed_spans`, :func:`seed_counts` — how many seeds each step's
  median has, as spans of steps (``3 seeds at epochs 1–10, 2 at epochs 11–12``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

__all__ = ["count_spans", "first_reaching", "median_band", "running_sum", "seed_counts", "seed_spans",
           "wide_steps"]


def wide_steps(metrics: pd.DataFrame, keys: Sequence[str]) -> pd.DataFrame:
    """``metrics`` (long: ``run_id, step, key, value``) as one row per run and step with a
    column per key of ``keys`` (the last value where a step logged a key twice; nan where a
    step did not log it). Columns ``run_id, step, *keys``, sorted by run and step."""
    columns = ["run_id", "step", *keys]
    if metrics.empty:
        return pd.DataFrame(columns=columns)
    frame = metrics.assign(key=metrics["key"].astype(str))
    frame = frame[frame["key"].isin(list(keys))]
    if frame.empty:
        return pd.DataFrame(columns=columns)
    wide = frame.pivot_table(index=["run_id", "step"], columns="key", values="value",
                             aggfunc="last").reset_index()
    wide.columns.name = None
    for key in keys:
        if key not in wide:
            wide[key] = np.nan
    return wide[columns].sort_values(["run_id", "step"]).reset_index(drop=True)


def running_sum(frame: pd.DataFrame, column: str, by: str = "run_id") -> pd.Series:
    """The running sum of ``column`` within each ``by`` group, in the frame's order; nan from
    the first nan of the group on (a step that was not timed leaves every later sum unknown)."""
    groups = frame.groupby(by, sort=False)[column]
    timed = groups.transform(lambda s: s.isna().cumsum() == 0).astype(bool)
    return groups.cumsum().where(timed)


def median_band(frame: pd.DataFrame, x: str = "epoch", y: str = "value", seed: str = "seed",
                cost: str | None = None, cost_scale: float = 1.0) -> pd.DataFrame:
    """Per ``x``, over the seeds that reached it: ``seeds`` (how many), ``median``, ``low`` and
    ``high`` (the seeds' min and max of ``y``) and, with ``cost``, ``cost`` (the median of
    the seeds' ``cost`` column there, times ``cost_scale``; nan where none is known). Columns
    ``x, seeds, median, low, high[, cost]``, in ``x`` order."""
    grouped = frame.groupby(x)
    values = grouped[y]
    out = pd.DataFrame({"seeds": grouped[seed].nunique(), "median": values.median(),
                        "low": values.min(), "high": values.max()})
    if cost is not None:
        out["cost"] = grouped[cost].median() * cost_scale
    return out.reset_index()


def first_reaching(band: pd.DataFrame, level: float, x: str = "epoch") -> tuple[float, float]:
    """``(x, cost)`` of the first row of :func:`median_band` whose median is ≥ ``level``
    (cost nan where the band has none); ``(nan, nan)`` where no row reaches it."""
    hit = band[band["median"] >= level]
    if hit.empty:
        return math.nan, math.nan
    row = hit.iloc[0]
    return float(row[x]), float(row["cost"]) if "cost" in band else math.nan


def count_spans(steps: Sequence[int], counts: Sequence[int]) -> list[tuple[int, int, int]]:
    """``(count, first step, last step)`` of each run of consecutive steps with one count."""
    spans: list[tuple[int, int, int]] = []
    for step, n in zip(steps, counts, strict=True):
        step, n = int(step), int(n)
        if spans and spans[-1][0] == n and spans[-1][2] == step - 1:
            spans[-1] = (n, spans[-1][1], step)
        else:
            spans.append((n, step, step))
    return spans


def _spans(band: pd.DataFrame, x: str) -> list[tuple[int, int, int]]:
    return count_spans(band[x].astype(int).tolist(), band["seeds"].astype(int).tolist())


def seed_spans(band: pd.DataFrame, x: str = "epoch") -> str:
    """How many seeds each step's median of :func:`median_band` has, as spans: ``3 seeds at
    epochs 1–3, 2 at epochs 4–10, 1 at epochs 11–12``; ``no seeds`` for an empty band."""
    spans = _spans(band, x)
    parts = [f"{n} at {x}{'s' if a != b else ''} {a}" + (f"–{b}" if a != b else "") for n, a, b in spans]
    if parts:
        parts[0] = parts[0].replace(" at", f" seed{'s' if spans[0][0] != 1 else ''} at", 1)
    return ", ".join(parts) or "no seeds"


def seed_counts(band: pd.DataFrame, x: str = "epoch") -> str:
    """:func:`seed_spans` in a legend's fewer words: ``3 at epochs 1–10, 2 at 11–12, 1 at 13``."""
    parts = [f"{n} at {a}" + (f"–{b}" if a != b else "") for n, a, b in _spans(band, x)]
    if parts:
        parts[0] = parts[0].replace(" at ", f" at {x}s " if "–" in parts[0] else f" at {x} ", 1)
    return ", ".join(parts) or "no seeds"
