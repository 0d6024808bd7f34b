"""Rendering: :class:`ReportTable` lists as rich tables, markdown, CSV, LaTeX or JSON."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from typing import Any

import pandas as pd
from rich.console import Console
from rich.table import Table

from tactile_rl.families.base import ReportTable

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


def _rich_table(t: ReportTable) -> Table:
    table = Table(title=t.title, caption=t.provenance + (f"\n{t.note}" if t.note else ""), caption_justify="left")
    for col in t.frame.columns:
        table.add_column(str(col), justify="right" if pd.api.types.is_numeric_dtype(t.frame[col]) else "left")
    for row in t.frame.itertuples(index=False):
        table.add_row(*(_cell(v) for v in row))
    return table


def to_markdown(tables: Sequence[ReportTable]) -> str:
    out = io.StringIO()
    for t in tables:
        out.write(f"### {t.title}\n\n")
        cols = [str(c) for c in t.frame.columns]
        out.write("| " + " | ".join(cols) + " |\n")
        out.write("|" + "|".join("---" for _ in cols) + "|\n")
        for row in t.frame.itertuples(index=False):
            out.write("| " + " | ".join(_cell(v).replace("|", "\\|") for v in row) + " |\n")
        out.write(f"\n_{t.provenance}_\n")
        if t.note:
            out.write(f"\n{t.note}\n")
        out.write("\n")
    return out.getvalue()


def to_csv(tables: Sequence[ReportTable]) -> str:
    out = io.StringIO()
    for i, t in enumerate(tables):
        if i:
            out.write("\n")
        out.write(f"# {t.title}\n# {t.provenance}\n")
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow([str(c) for c in t.frame.columns])
        for row in t.frame.itertuples(index=False):
            writer.writerow([_cell(v) for v in row])
    return out.getvalue()


_LATEX_ESCAPES = {"&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{", "}": r"\}",
                  "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "\\": r"\textbackslash{}"}


def _latex(text: str) -> str:
    return "".join(_LATEX_ESCAPES.get(ch, ch) for ch in text)


def to_latex(tables: Sequence[ReportTable]) -> str:
    out = io.StringIO()
    for t in tables:
        cols = [str(c) for c in t.frame.columns]
        out.write("\\begin{table}[ht]\n\\centering\n")
        out.write(f"\\caption{{{_latex(t.title)}. {_latex(t.provenance)}}}\n")
        out.write("\\begin{tabular}{" + "l" * len(cols) + "}\n\\hline\n")
        out.write(" & ".join(_latex(c) for c in cols) + " \\\\\n\\hline\n")
        for row in t.frame.itertuples(index=False):
            out.write(" & ".join(_latex(_cell(v)) for v in row) + " \\\\\n")
        out.write("\\hline\n\\end{tabular}\n\\end{table}\n\n")
    return out.getvalue()


def to_json(tables: Sequence[ReportTable]) -> str:
    payload = []
    for t in tables:
        frame = t.frame.astype(object).where(t.frame.notna(), None)
        payload.append({
            "title": t.title, "provenance": t.provenance, "note": t.note,
            "columns": [str(c) for c in t.frame.columns],
            "rows": [list(r) for r in frame.itertuples(index=False)],
        })
    return json.dumps(payload, indent=2, default=_json_default) + "\n"


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    return str(value)
