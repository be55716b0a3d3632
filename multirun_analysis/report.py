"""``analyze``: run directories -> analysis/ (Tables I-III, Fig. 3, branch counts)."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import pandas as pd

from .branches import branch_table
from .load import NoRunsError, SkippedRun, format_skipped, load_runs
from .render import Table, cells_frame, to_markdown, write_table
from .selection import per_run_counts
from .sweep_table import NAME as SWEEP
from .sweep_table import sweep_table
from .tables import table1, table2
from .transfer import table3
from .usage import usage_table

Log = Callable[[str], None]


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr)


def default_out(dirs: Sequence[str | os.PathLike[str]]) -> Path:
    """``analysis/`` inside the first given directory (its parent for a run.json path)."""
    first = Path(dirs[0])
    return (first.parent if first.is_file() else first) / "analysis"


def run_summary(df: pd.DataFrame) -> pd.DataFrame:
    """One row per run: identity, generations and selected-generation Test counts."""
    counts = per_run_counts(df, "selected")
    if "outcome" not in df.columns:
        df = df.assign(outcome="")
    meta = df.groupby("run_dir", sort=False).agg(
        outcome=("outcome", "first"),
        generations=("generations", "first"),
        first_executable_generation=("first_executable_generation", "first"),
        selected_generation=("selected_generation", "first"),
        episodes=("success", "size"),
    ).reset_index()
    counts = counts.rename(columns={"successes": "test_successes", "n": "test_n"})
    return meta.merge(counts, on="run_dir", how="left")[
        ["run_dir", "run_id", "experiment", "task", "task_role", "obs", "ref", "model", "agent", "method",
         "replicate", "outcome", "generations", "first_executable_generation", "selected_generation",
         "episodes", "test_successes", "test_n"]]


NOT_COUNTED_COLUMNS = ["run_dir", "task", "obs", "ref", "model", "agent", "method", "experiment", "status",
                       "reason"]


def not_counted_table(skipped: list[SkippedRun], counted: int) -> Table:
    """Every run directory found but left out of the tables (failed, interrupted, still running,
    unreadable, never started), with why; one row saying "none" when every run counted."""
    records = [{"run_dir": str(s.path), "task": s.task, "obs": s.obs, "ref": s.ref, "model": s.model,
                "agent": s.agent, "method": s.method, "experiment": s.experiment, "status": s.status, "reason": s.why}
               for s in skipped]
    header = ["Run directory", "Task", "Obs", "Ref", "Model", "Agent", "Status", "Reason"]
    rows = [[r["run_dir"], r["task"], r["obs"], r["ref"], r["model"], r["agent"], r["status"], r["reason"]]
            for r in records]
    total = counted + len(records)
    if rows:
        note = (f"{len(rows)} of {total} run directories not counted in any table. Runs whose agent never "
                "wrote an executable policy are results (outcome no_executable_policy, 0/N) and are counted.")
    else:
        rows = [["none", *[""] * (len(header) - 1)]]
        note = f"none: all {counted} run directories found were counted."
    return Table(name="runs_not_counted", caption="Runs not counted (infrastructure failures, interrupted, "
                                                  "still running or unreadable).",
                 header=header, rows=rows, data=pd.DataFrame(records, columns=NOT_COUNTED_COLUMNS),
                 align="l" * len(header), notes=[note])


def found_archives(dirs: Sequence[str | os.PathLike[str]]) -> list[Path]:
    """initial4/best4 archives (with a manifest) inside the given directories, e.g. a smoke sweep's."""
    out = []
    for d in dirs:  # at any depth: a sweep's archives/<writer>/r<replicate>/<kind>/
        for kind in ("initial4", "best4"):
            out += sorted(p.parent for p in Path(d).rglob(f"{kind}/manifest.json"))
    return list(dict.fromkeys(out))


# Why a table is not written when its builder finds no data.
NO_DATA_REASONS: dict[str, str] = {
    "sweep_table": "no run has Test rows",
    "table1_source": "no iterative/online runs with obs=full, ref=none outside table3_transfer",
    "table2_ablation": "fewer than two obs options among iterative ref=none runs",
    "table3_transfer": "no iterative target-task runs with obs=full",
    "llm_usage": "no run made LLM calls",
}


def _load(dirs: Sequence[str | os.PathLike[str]], warn: Log | None) -> tuple[pd.DataFrame, list[SkippedRun]]:
    if not dirs:
        raise NoRunsError("no directories given")
    df, skipped = load_runs(dirs)
    if skipped and warn is not None:
        warn(format_skipped(skipped))
    if df.empty:
        raise NoRunsError("no usable runs (status done with a readable results.parquet) below "
                          + ", ".join(str(d) for d in dirs))
    return df, skipped


def _write_tables(df: pd.DataFrame, out_dir: Path, reported: bool, notes: list[str],
                  say: Log, tables: list[Table]) -> dict[str, Path]:
    """The sweep table, Tables I-III and LLM usage (appended to ``tables``), and cells.csv (every cell's run ids and
    results-row count, from the tables' own provenance); a table without data is reported through ``say``."""
    builders: dict[str, Callable[[], Table | None]] = {
        "sweep_table": lambda: sweep_table(df, notes=notes),
        "table1_source": lambda: table1(df, reported=reported, notes=notes),
        "table2_ablation": lambda: table2(df, notes=notes),
        "table3_transfer": lambda: table3(df, notes=notes),
        "llm_usage": lambda: usage_table(df),
    }
    written: dict[str, Path] = {}
    for name, build in builders.items():
        table = build()
        if table is None:
            say(f"{name}: no data ({NO_DATA_REASONS[name]}), not written")
        else:
            written.update(write_table(table, out_dir))
            tables.append(table)
    cells = out_dir / "cells.csv"
    cells_frame(tables).to_csv(cells, index=False)
    written[cells.name] = cells
    return written


def _write_figure(df: pd.DataFrame, out_dir: Path, say: Log, tables: list[Table]) -> dict[str, Path]:
    """Fig. 3, the sweep table's figure and the cost figure (matplotlib only when a figure is drawn)."""
    from .figures import fig3
    from .figures_cost import cost_figure
    from .figures_sweep import sweep_figure

    figs = fig3(df, out_dir)
    if not figs:
        say("fig3_train_validation: no Train/Validation rows of source runs, not written")
    for t in tables:
        if t.name == SWEEP:
            figs.update(sweep_figure(t, out_dir))
    figs.update(cost_figure(df, out_dir))  # {} without LLM runs
    return figs


def _write_branch_counts(archives: list[Path], out_dir: Path, notes: list[str], say: Log,
                         tables: list[Table]) -> dict[str, Path]:
    if not archives:
        return {}
    table = branch_table(archives, notes=notes)
    if table is None:
        say("branch_counts: no archived implementations found, not written")
        return {}
    tables.append(table)
    return write_table(table, out_dir)


def _write_not_counted(skipped: list[SkippedRun], counted: int, out_dir: Path, say: Log) -> dict[str, Path]:
    table = not_counted_table(skipped, counted)
    md, csv = out_dir / f"{table.name}.md", out_dir / f"{table.name}.csv"
    md.write_text(to_markdown(table), encoding="utf-8")
    table.data.to_csv(csv, index=False)
    say(to_markdown(table).rstrip())
    return {md.name: md, csv.name: csv}


def analyze(
    dirs: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str] | None = None,
    *,
    archives: Iterable[str | os.PathLike[str]] = (),
    reported: bool = True,
    log: Log | None = None,
    warn: Log | None = _stderr,
    html: bool = False,
) -> dict[str, Path]:
    """Load every run below ``dirs`` and write the tables and figure into ``out``.

    Returns file name -> path of everything written. ``log`` gets progress notes (tables not
    written and why, runs counted as 0) and the runs-not-counted table (also written as
    runs_not_counted.md/.csv; it says "none" when every run counted); ``warn`` gets the
    skipped-runs line. ``html``: also report.html and its assets (``multirun_analysis.html``).
    Raises NoRunsError when no usable run is found.
    """
    df, skipped = _load(dirs, warn)
    say: Log = log or (lambda _msg: None)
    out_dir = Path(out) if out is not None else default_out(dirs)
    out_dir.mkdir(parents=True, exist_ok=True)
    say(f"loaded {df['run_dir'].nunique()} runs, {len(df)} episodes")

    notes: list[str] = []
    tables: list[Table] = []
    written = _write_tables(df, out_dir, reported, notes, say, tables)
    written.update(_write_figure(df, out_dir, say, tables))
    archive_list = [Path(a) for a in archives] or found_archives(dirs)
    written.update(_write_branch_counts(archive_list, out_dir, notes, say, tables))
    written.update(_write_not_counted(skipped, int(df["run_dir"].nunique()), out_dir, say))
    summary_path, summary = out_dir / "runs.csv", run_summary(df)
    summary.to_csv(summary_path, index=False)
    written[summary_path.name] = summary_path
    for note in dict.fromkeys(notes):
        say(note)
    if html:
        from .html import write_report  # jinja2 only when a report is written

        written.update(write_report(df, tables, not_counted_table(skipped, int(df["run_dir"].nunique())),
                                    summary, dict(written), out_dir, [str(d) for d in dirs]))
    return written
