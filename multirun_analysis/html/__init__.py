"""The sweep as a static HTML report: ``report.html`` plus ``report_files/`` (figures, one page per run,
videos). Self-contained: no server, no network, no JavaScript libraries."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from ..render import Table
from .index import copy_figures, flatten, html_table, not_counted, run_links, runs_table
from .pages import ASSETS, RUNS, render, run_slugs
from .run_page import write_run_page

REPORT = "report.html"


def write_report(df: pd.DataFrame, tables: list[Table], not_counted_t: Table, summary: pd.DataFrame,
                 written: dict[str, Path], out_dir: Path, dirs: Sequence[str]) -> dict[str, Path]:
    """Write ``out_dir/report.html`` and its assets (``report_files/``: figures, run pages, videos);
    return {"report.html": path}."""
    runs = df.groupby("run_dir", sort=False)["run_id"].first()
    slugs = run_slugs([str(d) for d in runs.index], [str(r) for r in runs])
    assets = out_dir / ASSETS
    for run_dir, rows in df.groupby("run_dir", sort=False):
        write_run_page(Path(str(run_dir)), rows, assets / RUNS, slugs[str(run_dir)])
    links = run_links(df, slugs, f"{ASSETS}/{RUNS}")
    figures = copy_figures(written, assets / "figures", f"{ASSETS}/figures")
    report = render("report.html", out_dir / REPORT, dirs=[str(d) for d in dirs],
                    tables=[html_table(t, links) for t in flatten(tables)], figures=figures,
                    runs=runs_table(summary, slugs, f"{ASSETS}/{RUNS}"), not_counted=not_counted(not_counted_t),
                    n_runs=len(slugs), n_episodes=len(df))
    return {REPORT: report}


__all__ = ["REPORT", "write_report"]
