"""What a table compares with the paper: each row's basis, the line that says what the table
shows, and the paper's tables and figures a study's report stands beside.

A family's tables (``families/<name>/report.py``) put the basis of each row's comparison in
the frame itself, as a ``basis`` column (:data:`BASIS_COLUMN`), so every format carries it —
rich, markdown, CSV, LaTeX, JSON and ``trl report html``, which tags each of the row's own
cells with it. The four bases (:data:`BASES`):

- ``calibrated``: the simulator was tuned so that this value comes out (contour:
  ``calibration.CALIBRATED``): agreement is by construction, not evidence;
- ``emergent``: at the paper's scale and not tuned on it: a reproduction, agreement or not;
- ``reduced scale``: our runs are smaller than the paper's (a budget below ``paper``, fewer
  epochs or timesteps than the paper's, fewer tasks in a mean): read the direction, not the
  number;
- ``not yet measured``: the paper has it, our runs do not yet (a paper table or figure no
  run of the store draws: :class:`PaperPart`, :func:`missing_parts`).

A row with nothing of the paper's to compare with has an empty basis.

:class:`ComparedTable` is a :class:`~tactile_rl.families.base.ReportTable` with one more
field, ``shows``: a short line generated from the same comparisons as the table's rows
("total reward Q 130 (paper 180), CLUP 178 (paper 241): CLUP above Q, as in the paper"),
never a hand-written claim. Like :mod:`tactile_rl.report.figures`, this module reaches no
store, so families import it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

from tactile_rl.families.base import ReportTable

BASIS_COLUMN = "basis"
"""The frame column that holds each row's basis."""

Basis = Literal["calibrated", "emergent", "reduced scale", "not yet measured"]
CALIBRATED: Basis = "calibrated"
EMERGENT: Basis = "emergent"
REDUCED_SCALE: Basis = "reduced scale"
NOT_YET_MEASURED: Basis = "not yet measured"
BASES: dict[str, str] = {
    CALIBRATED: "the simulator was tuned so that this value comes out: agreement by construction, not evidence",
    EMERGENT: "at the paper's scale, not tuned on it: a reproduction, whether it agrees or not",
    REDUCED_SCALE: "our runs are smaller than the paper's (budget, epochs, timesteps or tasks): "
                   "read the direction, not the number",
    NOT_YET_MEASURED: "the paper has it; no run in this store has measured it yet",
}
"""Each basis and what it means (the legend of ``trl report html``)."""

PAPER_BUDGET = "paper"
"""The budget that runs the paper's own settings; every other budget is a reduced scale."""


@dataclass(frozen=True)
class ComparedTable(ReportTable):
    """A table with the line that says what it shows (:attr:`shows`)."""

    shows: str = ""
    """One generated line: what the table's comparisons come to, with the paper's values
    beside ours; empty where it has nothing to compare."""


def shows_of(table: ReportTable) -> str:
    """A table's "what this shows" line ('' for a plain :class:`ReportTable`)."""
    return getattr(table, "shows", "")


def scale_basis(budget: str, full: bool = True, calibrated: bool = False) -> Basis:
    """The basis of a row measured at ``budget``: ``calibrated`` where the simulator was
    tuned on the value (at any scale: agreement by construction either way), else ``reduced
    scale`` below the paper's budget or where the runs fall short of the paper's size
    (``full`` False: fewer epochs, timesteps or tasks), else ``emergent``."""
    if calibrated:
        return CALIBRATED
    if budget != PAPER_BUDGET or not full:
        return REDUCED_SCALE
    return EMERGENT


def not_run_note(expected: Sequence[str], present: Iterable[str], what: str = "not shown") -> str:
    """`` Not run: Q-decay (not shown).`` for the experiments of ``expected`` without runs (in
    ``expected``'s order), ``what`` saying what the table does about them; '' where every
    one ran."""
    ran = set(present)
    missing = [e for e in expected if e not in ran]
    if not missing:
        return ""
    return f" Not run: {', '.join(missing)} ({what})."


def number(value: float, digits: int = 3) -> str:
    """A value as the tables print it: ``digits`` significant digits, thousands with commas,
    ``nan`` for a missing one."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "nan"
    v = float(value)
    if abs(v) >= 1e4:
        return f"{v:,.0f}"
    if v == int(v) and abs(v) < 1e4:
        return f"{int(v)}"
    return f"{v:.{digits}g}"


@dataclass(frozen=True)
class PaperPart:
    """One of a paper's tables or figures, and the experiments whose runs draw it.

    A family's report module (the module defining its ``tables``) lists them as
    ``PAPER_PARTS``; ``trl report html`` marks each one no table or figure of the store
    draws ``not yet measured``, naming the experiments it needs, and names the experiments
    of a drawn one that have not run."""

    name: str
    """How the report's table titles or figure captions begin (``Table 4``, ``Fig. 8``)."""
    kind: Literal["table", "figure"]
    what: str
    """What it shows, in a few words."""
    experiments: tuple[str, ...]
    """The experiments whose runs it is drawn from."""
    needs_all: bool = False
    """True where it is drawn only once every experiment has run (a ratio of two); False
    where any of them draws it."""
    alternatives: tuple[tuple[str, ...], ...] = ()
    """Other sets of experiments that draw it as well (the curricula figures: the whole chains,
    or the 96-env study's phase1-* then phase23-*); what it lacks is named from the set that
    lacks fewest (the first, on a tie)."""

    def lacking(self, ran: set[str]) -> list[str]:
        """The experiments of the set (:attr:`experiments` or an alternative) that lacks fewest
        runs, those not in ``ran``; empty where one set has all of them."""
        return min(([e for e in s if e not in ran] for s in (self.experiments, *self.alternatives)), key=len)

    def matches(self, heading: str) -> bool:
        """Whether a table title or figure caption is this part's (``Table 4 — …``,
        ``Fig. 1 (phase 1 at 96 envs) — …``)."""
        return heading == self.name or heading.startswith((self.name + " ", self.name + ","))


def missing_parts(parts: Sequence[PaperPart], headings: Iterable[str],
                  present: Iterable[str]) -> list[tuple[PaperPart, list[str]]]:
    """Each part of ``parts`` with the experiments it lacks: the parts no heading (table
    titles, figure captions) matches, with all their experiments not in ``present``, or all
    of them where every one ran (then the runs drew nothing: too short, or not done); and
    the drawn parts some of whose experiments have not run, with those. Parts complete are
    left out."""
    headings = list(headings)
    ran = set(present)
    out: list[tuple[PaperPart, list[str]]] = []
    for part in parts:
        lacking = part.lacking(ran)
        drawn = any(part.matches(h) for h in headings)
        if not drawn:
            out.append((part, lacking or list(part.experiments)))
        elif lacking:
            out.append((part, lacking))
    return out
