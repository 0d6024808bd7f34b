"""Rendering: :class:`ReportTable` lists as rich tables, markdown, CSV, LaTeX or JSON."""

from __future__ import annotations

import io
import json
import math
from collections.abc import Sequence
from typing import Any

import pandas as pd
from rich.console import Console
from rich.table import Table

from tactile_rl.families.base import ReportTable
from tactile_rl.report.compare import BASIS_COLUMN, NOT_YET_MEASURED, shows_of

TABLE_FORMATS = ("rich", "markdown", "csv", "latex", "json")


def render_tables(tables: Sequence[ReportTable], fmt: str, console: Console) -> None:
    """Print tables in ``fmt`` (one of :data:`TABLE_FORMATS`) to ``console``."""
    if fmt == "rich":
        for t in tables:
            console.print(_rich_table(t))
            console.print()
        return
    text = {"markdown": to_markdown, "csv": to_csv, "latex": to_latex, "json": to_json}[fmt](tables)
    console.print(text, markup=False, highlight=False, soft_wrap=True, end="")


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return f"{value:.3g}" if abs(value) < 1e4 else f"{value:,.0f}"
    return str(value)


def shows_line(t: ReportTable) -> str:
    """``What this shows: …`` (the table's generated line), or '' where it has none."""
    shows = shows_of(t)
    return f"What this shows: {shows}" if shows else ""


def _rich_table(t: ReportTable) -> Table:
    caption = "\n".join(part for part in (t.provenance, shows_line(t), t.note) if part)
    table = Table(title=t.title, caption=caption, caption_justify="left")
    for col in t.frame.columns:
        table.add_column(str(col), justify="right" if pd.api.types.is_numeric_dtype(t.frame[col]) else "left")
    for row in text_rows(t):
        table.add_row(*row)
    return table


def text_rows(t: ReportTable) -> list[list[str]]:
    """The table's cells as the text every format prints: 3 significant digits, ``nan``;
    in a row whose basis is ``not yet measured``, ``not run`` for its missing values."""
    columns = list(t.frame.columns)
    basis_at = columns.index(BASIS_COLUMN) if BASIS_COLUMN in columns else None
    rows = []
    for row in t.frame.itertuples(index=False):
        pending = basis_at is not None and row[basis_at] == NOT_YET_MEASURED
        rows.append(["not run" if pending and _missing(v) else _cell(v) for v in row])
    return rows


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _text_frame(t: ReportTable) -> pd.DataFrame:
    """The table's cells as the text every format prints (:func:`text_rows`)."""
    return pd.DataFrame(text_rows(t), columns=[str(c) for c in t.frame.columns], dtype=object)


def _comment_lines(text: str) -> str:
    return "".join(f"# {line}\n" for line in text.splitlines())


def to_markdown(tables: Sequence[ReportTable]) -> str:
    """GitHub markdown (pandas' ``to_markdown``, through tabulate): a ``###`` title, the
    table, the provenance in italics and the note."""
    out = io.StringIO()
    for t in tables:
        # tabulate does not escape the column separator inside cells
        frame = _text_frame(t).map(lambda text: text.replace("|", "\\|"))
        align = ["right" if pd.api.types.is_numeric_dtype(t.frame[c]) else "left" for c in t.frame.columns]
        # our cell text as it is: tabulate would re-read "1.23e+03" as a number and reprint it
        text = frame.to_markdown(index=False, tablefmt="pipe", disable_numparse=True, colalign=align)
        out.write(f"### {t.title}\n\n{text}\n")
        out.write(f"\n_{t.provenance}_\n")
        if shows_line(t):
            out.write(f"\n{shows_line(t)}\n")
        if t.note:
            out.write(f"\n{t.note}\n")
        out.write("\n")
    return out.getvalue()


def to_csv(tables: Sequence[ReportTable]) -> str:
    """CSV (pandas' ``to_csv``), each table preceded by ``#`` lines: title, provenance, note."""
    out = io.StringIO()
    for i, t in enumerate(tables):
        if i:
            out.write("\n")
        out.write(_comment_lines(t.title) + _comment_lines(t.provenance) + _comment_lines(shows_line(t))
                  + _comment_lines(t.note))
        _text_frame(t).to_csv(out, index=False, lineterminator="\n")
    return out.getvalue()


_LATEX_ESCAPES = {"&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{", "}": r"\}",
                  "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "\\": r"\textbackslash{}"}


def _latex(text: str) -> str:
    """Escape a caption for LaTeX (pandas escapes the cells, not the caption)."""
    return "".join(_LATEX_ESCAPES.get(ch, ch) for ch in text)


def to_latex(tables: Sequence[ReportTable]) -> str:
    """LaTeX ``table`` floats (pandas' ``Styler.to_latex``; booktabs rules), the caption
    holding title, provenance and note."""
    out = io.StringIO()
    for t in tables:
        frame = _text_frame(t)
        styler = frame.style.hide(axis="index").format(escape="latex").format_index(escape="latex", axis=1)
        caption = ". ".join(_latex(part) for part in (t.title, t.provenance, shows_line(t), t.note) if part)
        out.write(styler.to_latex(
            caption=caption, position="ht", position_float="centering", hrules=True,
            column_format="l" * len(frame.columns),
        ))
        out.write("\n")
    return out.getvalue()


def to_json(tables: Sequence[ReportTable]) -> str:
    payload = []
    for t in tables:
        frame = t.frame.astype(object).where(t.frame.notna(), None)
        columns = [str(c) for c in t.frame.columns]
        rows = [list(r) for r in frame.itertuples(index=False)]
        payload.append({
            "title": t.title, "provenance": t.provenance, "shows": shows_of(t), "note": t.note,
            "columns": columns,
            "rows": rows,
            # the same rows keyed by column, so a field such as a row's `basis` is read by name
            "records": [dict(zip(columns, r, strict=True)) for r in rows],
        })
    return json.dumps(payload, indent=2, default=_json_default) + "\n"


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    return str(value)
