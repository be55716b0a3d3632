"""report.html: Tables I-III (cells linked to the runs behind them), the figures, runs counted and not."""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from ..render import CellSource, Table
from ..sweep_table import NAME as SWEEP

Link = tuple[str, str]  # label, href


@dataclass
class Cell:
    text: str
    links: list[Link] = field(default_factory=list)
    numeric: bool = False


@dataclass
class HtmlTable:
    anchor: str
    title: str
    header: list[str]
    rows: list[list[Cell]]
    notes: list[str] = field(default_factory=list)


def flatten(tables: list[Table]) -> list[Table]:
    out = []
    for t in tables:
        out.append(t)
        out += flatten(t.companions)
    return out


def _row_key(row: list[str], sources: dict[tuple[str, str], CellSource]) -> str:
    """The label cells.csv gives a display row: its first cell, its second (Table III's target task),
    or both joined as the differences table does."""
    keys = {k for k, _ in sources}
    for key in (row[0], *(row[1:2]), f"{row[0]}: {row[1]}" if len(row) > 1 else ""):
        if key in keys:
            return key
    return row[0]


def html_table(t: Table, links: dict[str, list[Link]]) -> HtmlTable:
    """``t`` with each cell that has runs behind it linking to their pages (``links``: run id -> pages)."""
    sources = {(c.row, c.column): c for c in t.cells}
    rows = []
    for i, row in enumerate(t.rows):
        key = t.row_keys[i] if t.row_keys else _row_key(row, sources)
        cells = []
        for j, text in enumerate(row):
            src = sources.get((key, t.header[j])) if j < len(t.header) else None
            found = [link for rid in (src.run_ids if src else ()) for link in links.get(rid, [])]
            cells.append(Cell(text, found, numeric=j > 0 and t.alignment()[j:j + 1] == "r"))
        rows.append(cells)
    title = f"Table {t.number}: {t.caption}" if t.number else t.caption
    return HtmlTable(t.name, title, list(t.header), rows, list(t.notes))


def run_links(df: pd.DataFrame, slugs: dict[str, str], prefix: str) -> dict[str, list[Link]]:
    """run id -> (label, href) of every counted run with that id."""
    out: dict[str, list[Link]] = {}
    runs = df.groupby("run_dir", sort=False).first().reset_index()
    for r in runs.itertuples():
        label = f"{r.task} r{r.replicate}" + ("" if str(r.ref) == "none" else f" {r.ref}")
        out.setdefault(str(r.run_id), []).append((label, f"{prefix}/{slugs[r.run_dir]}.html"))
    return out


def runs_table(summary: pd.DataFrame, slugs: dict[str, str], prefix: str) -> HtmlTable:
    """runs.csv's rows, each linking to its run page."""
    cols = ["task", "model", "agent", "obs", "ref", "method", "replicate", "outcome", "selected_generation",
            "test_successes", "test_n"]
    header = ["Run", "Task", "Model", "Agent", "Obs", "Ref", "Method", "Rep.", "Outcome", "Selected", "Test"]
    rows = []
    for r in summary.to_dict("records"):
        link = [(str(r["run_id"]), f"{prefix}/{slugs[r['run_dir']]}.html")]
        vals = [_fmt(r[c]) for c in cols[:-2]]
        test = f"{_fmt(r['test_successes'])}/{_fmt(r['test_n'])}"
        rows.append([Cell("", link), *[Cell(v) for v in vals], Cell(test, numeric=True)])
    return HtmlTable("runs", f"Runs counted ({len(rows)})", header, rows)


def not_counted(t: Table) -> HtmlTable:
    return HtmlTable("runs_not_counted", t.caption, list(t.header), [[Cell(c) for c in row] for row in t.rows],
                     list(t.notes))


def _fmt(x: object) -> str:
    return "" if x is None or (isinstance(x, float) and pd.isna(x)) or x is pd.NA else str(x)


def copy_figures(written: dict[str, Path], dest: Path, prefix: str) -> list[Link]:
    """The analysis's PNGs copied into the assets, the sweep table's first; (name, src) for each."""
    out = []
    for name, path in sorted(written.items(), key=lambda item: (item[1].stem != SWEEP, item[0])):
        if path.suffix == ".png" and path.is_file():
            dest.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, dest / path.name)
            out.append((path.stem, f"{prefix}/{path.name}"))
    return out
