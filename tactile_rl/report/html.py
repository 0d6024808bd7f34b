"""``trl report html``: a static page per study, the paper's tables with ours beside them.

:func:`build_site` writes ``<out>/index.html`` and, per family with a report, ``<out>/<family>/
index.html`` with its figures as PNG files beside it. A page holds, from the same
:class:`~tactile_rl.families.base.ReportData` as ``trl report tables`` and ``figures``:

- what is missing: the paper's tables and figures (the family report module's ``PAPER_PARTS``,
  :class:`~tactile_rl.report.compare.PaperPart`) that no run of the store draws yet, marked
  ``not yet measured`` with the experiments they need, and the experiments a drawn one lacks;
- the runs behind the page (every run of the family in the store, whatever its status);
- every table (the family's, then its analyses'), each cell of ours tagged with its row's
  ``basis`` (:mod:`tactile_rl.report.compare`; the table data's own column, not the page's
  choice), with its "what this shows" line, note and provenance line;
- every figure with its caption (the figure's own, from the file's metadata) and provenance.

Provenance lines add the code version the store recorded for their runs
(:func:`~tactile_rl.report.provenance.code_versions`). The pages are written by Jinja2 templates
(``report/templates/``, autoescaped); they load nothing from the network and run no script,
so they read the same from ``file://`` as from a web server.
"""

from __future__ import annotations

import inspect
import re
import shutil
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from tactile_rl.families import get_family
from tactile_rl.families.base import FamilyContract, Lazy, ReportTable
from tactile_rl.report.build import (
    families_with_reports,
    family_figures,
    family_tables,
    report_data,
)
from tactile_rl.report.compare import (
    BASES,
    BASIS_COLUMN,
    PaperPart,
    missing_parts,
    shows_of,
)
from tactile_rl.report.provenance import code_versions
from tactile_rl.report.render import text_rows
from tactile_rl.store import display_url

if TYPE_CHECKING:
    from tactile_rl.specs import Registry
    from tactile_rl.store import Store

PAGE = "index.html"
"""Each page's file name: ``<out>/index.html`` and ``<out>/<family>/index.html``."""


@dataclass(frozen=True)
class Cell:
    """One cell as the page shows it: its text and what it is (``label``, ``paper``, ``ours``,
    ``basis``), and for ours the row's basis."""

    text: str
    kind: str
    basis: str = ""
    numeric: bool = False

    @property
    def css(self) -> str:
        classes = [f"cell-{self.kind}"]
        if self.numeric:
            classes.append("num")
        if self.basis:
            classes.append("basis-" + self.basis.replace(" ", "-"))
        return " ".join(classes)

    @property
    def hint(self) -> str:
        """The cell's tooltip: its basis and what that means."""
        if self.kind == "paper":
            return "the paper's value" if self.text != "–" else "no value in the paper"
        if self.basis:
            return f"{self.basis}: {BASES.get(self.basis, '')}"
        return ""


@dataclass(frozen=True)
class TableView:
    title: str
    shows: str
    note: str
    provenance: str
    columns: list[str]
    rows: list[list[Cell]]
    bases: list[str]
    """The bases its rows carry, in the order of :data:`BASES`."""


@dataclass(frozen=True)
class FigureView:
    src: str
    """The file's name, beside the page."""
    caption: str
    provenance: str


@dataclass(frozen=True)
class MissingView:
    name: str
    kind: str
    what: str
    lacking: list[str]
    drawn: bool
    """True where some of it is drawn (the experiments listed have not run)."""


@dataclass(frozen=True)
class RunGroup:
    experiment: str
    task: str
    budget: str
    seeds: str
    status: str


@dataclass
class StudyPage:
    """One study's page."""

    family: str
    title: str
    paper: str
    store: str
    tables: list[TableView] = field(default_factory=list)
    figures: list[FigureView] = field(default_factory=list)
    missing: list[MissingView] = field(default_factory=list)
    runs: list[RunGroup] = field(default_factory=list)
    code: str = ""
    drawn_note: str = ""
    """Why the store's runs draw nothing (none done, none logged yet), where they draw nothing."""

    @property
    def href(self) -> str:
        return f"{self.family}/{PAGE}"

    @property
    def status(self) -> str:
        """One line for the index: what the page shows and lacks."""
        if not self.runs:
            return "no runs in this store yet"
        parts = [f"{len(self.tables)} table{'s' * (len(self.tables) != 1)}",
                 f"{len(self.figures)} figure{'s' * (len(self.figures) != 1)}"]
        absent = [m for m in self.missing if not m.drawn]
        if absent:
            parts.append(f"{len(absent)} of the paper's tables and figures not yet measured")
        lacking = list(dict.fromkeys(e for m in self.missing for e in m.lacking))
        line = ", ".join(parts)
        return line + (f"; not run: {', '.join(lacking)}" if lacking else "")


@dataclass(frozen=True)
class Site:
    """What :func:`build_site` wrote: the index, the pages, and the figure files."""

    index: Path
    pages: dict[str, Path]
    studies: list[StudyPage]
    figures: list[Path]


def build_site(store: Store, out: Path, registry: Registry, include_unfinished: bool = False,
               family: str | None = None, options: Mapping[str, str] | None = None) -> Site:
    """Write the index and a page per family with a report (``family`` alone where given)
    under ``out``; figures as PNG beside their page. A study without runs gets a page that
    says so and lists what the paper has. ``options``: report options by name
    (``report.build.parse_report_options``). Returns what was written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    studies: list[StudyPage] = []
    figures: list[Path] = []
    pages: dict[str, Path] = {}
    env = _environment()
    for name in families_with_reports(family):
        page, written = _study(store, name, out / name, registry, include_unfinished, options)
        studies.append(page)
        figures += written
        path = out / name / PAGE
        path.write_text(env.get_template("study.html.j2").render(page=page, bases=BASES), encoding="utf-8")
        pages[name] = path
    index = out / PAGE
    index.write_text(env.get_template("index.html.j2").render(
        studies=studies, store=display_url(store.url), bases=BASES), encoding="utf-8")
    return Site(index, pages, studies, figures)


def _environment() -> Any:
    import jinja2

    return jinja2.Environment(loader=jinja2.PackageLoader("tactile_rl.report", "templates"),
                              autoescape=jinja2.select_autoescape(["html", "j2"]),
                              undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)


def _study(store: Store, name: str, folder: Path, registry: Registry, include_unfinished: bool,
           options: Mapping[str, str] | None = None) -> tuple[StudyPage, list[Path]]:
    fam = get_family(name)
    spec = registry.families.get(name)
    page = StudyPage(family=name, title=spec.title if spec else name, paper=spec.paper if spec else "",
                     store=display_url(store.url))
    if folder.exists():  # figures of an earlier build of this page go: the page names only its own
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    every = store.runs_frame(family=name)
    page.runs = _run_groups(every)
    data = report_data(store, name, include_unfinished, registry.budgets, options)
    written: list[Path] = []
    if data is not None:
        page.code = code_versions(data.runs)
        tables = family_tables(fam, data)
        written = family_figures(fam, data, folder, "png")
        page.tables = [_table_view(t, data.runs) for t in tables]
        page.figures = [_figure_view(p, data.runs) for p in written]
    elif len(every):
        page.drawn_note = ("no run of this study is done yet" if not include_unfinished
                           else "no run of this study has logged metrics yet")
    headings = [t.title for t in page.tables] + [f.caption for f in page.figures]
    present = set(data.runs["experiment"]) if data is not None else set()
    page.missing = [MissingView(part.name, part.kind, part.what, lacking,
                                drawn=any(part.matches(h) for h in headings))
                    for part, lacking in missing_parts(paper_parts(fam), headings, present)]
    return page, written


def paper_parts(family: FamilyContract) -> Sequence[PaperPart]:
    """The paper's tables and figures a family's report draws: ``PAPER_PARTS`` of the module
    that defines its ``tables`` (none where it declares none, as a plug-in may)."""
    fn: Any = family.tables if family.tables is not None else family.figures
    if isinstance(fn, Lazy):
        fn = fn.resolve()
    module = sys.modules.get(getattr(fn, "__module__", "") or "") or inspect.getmodule(fn)
    parts = getattr(module, "PAPER_PARTS", ())
    return tuple(p for p in parts if isinstance(p, PaperPart))


CONTEXT_COLUMNS = frozenset({"seeds", "epochs", "tasks", "trials"})
"""Columns that say how much a row rests on (seeds, epochs), not a value compared with the paper."""


def _kinds(frame: pd.DataFrame) -> list[str]:
    """Each column's kind: the leading text columns name the row (``label``), ``paper*`` the
    paper's, ``basis`` the basis, :data:`CONTEXT_COLUMNS` how much the row rests on
    (``context``), every other column is ours."""
    kinds: list[str] = []
    leading = True
    for col in frame.columns:
        text = not pd.api.types.is_numeric_dtype(frame[col])
        name = str(col)
        if name == BASIS_COLUMN:
            kinds.append("basis")
        elif name in CONTEXT_COLUMNS:
            kinds.append("context")
        elif name.startswith("paper"):
            kinds.append("paper")
            leading = False
        elif leading and text:
            kinds.append("label")
        else:
            kinds.append("ours")
            leading = False
    return kinds


def _table_view(t: ReportTable, runs: pd.DataFrame) -> TableView:
    kinds = _kinds(t.frame)
    columns = [str(c) for c in t.frame.columns]
    basis_at = columns.index(BASIS_COLUMN) if BASIS_COLUMN in columns else None
    numeric = [pd.api.types.is_numeric_dtype(t.frame[c]) for c in t.frame.columns]
    rows: list[list[Cell]] = []
    seen: set[str] = set()
    for values, texts in zip(t.frame.itertuples(index=False), text_rows(t), strict=True):
        basis = str(values[basis_at]) if basis_at is not None and isinstance(values[basis_at], str) else ""
        seen.add(basis)
        cells = []
        for kind, text, is_num in zip(kinds, texts, numeric, strict=True):
            shown = "–" if text == "nan" else text
            cells.append(Cell(shown, kind, basis if kind in ("ours", "basis") else "", is_num))
        rows.append(cells)
    return TableView(title=t.title, shows=shows_of(t), note=t.note, provenance=with_code(t.provenance, runs),
                     columns=columns, rows=rows, bases=[b for b in BASES if b in seen])


def _figure_view(path: Path, runs: pd.DataFrame) -> FigureView:
    from PIL import Image

    with Image.open(path) as image:
        text: dict[str, str] = dict(getattr(image, "text", {}) or {})
    return FigureView(src=path.name, caption=text.get("Title", path.stem),
                      provenance=with_code(text.get("Description", ""), runs))


_EXPERIMENTS = re.compile(r"^experiments (?P<experiments>.*?) · budget (?P<budgets>.*?) · ")


def with_code(provenance: str, runs: pd.DataFrame) -> str:
    """``provenance`` (``experiments … · budget … · seeds … · store …``) with the code version
    of the runs it names (its experiments at its budgets) added, unless it has one."""
    if not provenance or " · code " in provenance:
        return provenance
    match = _EXPERIMENTS.match(provenance)
    if match is None or not {"experiment", "budget"} <= set(runs.columns):
        return provenance
    experiments = match["experiments"].split(", ")
    budgets = match["budgets"].split(", ")
    named = runs[runs["experiment"].isin(experiments) & runs["budget"].isin(budgets)]
    return f"{provenance} · {code_versions(named)}"


def _ranges(values: list[int]) -> str:
    """``[0, 1, 2, 4]`` → ``0–2, 4``."""
    parts: list[tuple[int, int]] = []
    for v in sorted(set(values)):
        if parts and parts[-1][1] == v - 1:
            parts[-1] = (parts[-1][0], v)
        else:
            parts.append((v, v))
    return ", ".join(f"{a}" if a == b else f"{a}–{b}" for a, b in parts)


def _run_groups(runs: pd.DataFrame) -> list[RunGroup]:
    """The family's runs per experiment, task and budget: seeds and how many have which status."""
    out = []
    for (exp, task, budget), group in runs.groupby(["experiment", "task", "budget"], sort=False):
        counts = group["status"].astype(str).value_counts()
        status = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
        out.append(RunGroup(str(exp), str(task), str(budget), _ranges([int(s) for s in group["seed"]]), status))
    return out

