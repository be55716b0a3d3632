"""The sweep table: Test success by every key that varied across the runs, whatever was swept
(``sweep_keys`` says which keys), with Wilson intervals and paired differences against each
factor's baseline level. Written for any set of runs, beside the paper's tables."""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from .render import CellSource, Table, cell_source, fmt_delta, fmt_pct_count_ci
from .selection import case_key, count_columns, counts_of, test_episodes
from .stats import PairedDifference, fmt_interval, paired_bootstrap, paired_units
from .sweep_keys import column_name, constant_keys, factors, levels, run_keys

NAME = "sweep_table"
SUCCESS = "Test success (%)"
ALL_RUNS = "all runs"
BASELINE = "baseline"
NO_BASELINE = "no baseline cell"
NO_SHARED = "no shared cases"
NOTES = [
    "Cells: Test success of the selected generation (an online run: every Test episode; a run with no "
    "executable policy counts 0 on each of its Test cases), pooled over the runs of the cell "
    "(replicates); [lo, hi]: Wilson 95% interval.",
    "\u0394 KEY vs LEVEL: this cell minus the cell that differs only in KEY, set to its baseline LEVEL "
    "(ref=none, obs=full, else the first level), in percentage points, with a paired bootstrap 95% "
    "interval over the (replicate, case) units both cells ran (10,000 draws).",
]
TASK_NOTE = "No \u0394 for task: different tasks' Test cases are different scenes, so they do not pair."


@dataclass(frozen=True)
class Sweep:
    """The runs' factors and levels, and the counted Test episodes with each run's key values."""

    factors: list[str]
    levels: dict[str, list[str]]
    episodes: pd.DataFrame
    constants: dict[str, str]
    runs: int


def _flag(method: str) -> str | None:
    return None if method == "online" else "selected"


def sweep_episodes(df: pd.DataFrame, notes: list[str] | None = None) -> pd.DataFrame:
    """The Test episodes Table I would count for each run (selected generation; online: all)."""
    parts = [test_episodes(g, _flag(str(method)), notes) for method, g in df.groupby("method", sort=True)]
    return pd.concat(parts, ignore_index=True) if parts else test_episodes(df, "selected", notes)


def _column(key: str) -> str:
    """The episodes' column holding a factor's value (apart from the identity columns)."""
    return f"key:{key}"


def describe(df: pd.DataFrame, notes: list[str] | None = None) -> Sweep:
    """The factors of the runs in ``df`` and their Test episodes, each with its run's key values."""
    runs, keys = run_keys(df)
    chosen = factors(runs, keys)
    eps = sweep_episodes(df, notes)
    keyed = runs[["run_dir", *chosen]].rename(columns={k: _column(k) for k in chosen})
    eps = eps.merge(keyed, on="run_dir", how="left")
    return Sweep(chosen, {k: levels(k, runs[k]) for k in chosen}, eps, constant_keys(runs, keys), len(runs))


def _cells(s: Sweep) -> list[tuple[str, ...]]:
    """The level combinations present, ordered by each factor's levels (baselines first)."""
    if not s.factors:
        return [()]
    present = set(s.episodes[[_column(k) for k in s.factors]].itertuples(index=False, name=None))
    rank = {k: {v: i for i, v in enumerate(s.levels[k])} for k in s.factors}
    return sorted(present, key=lambda c: tuple(rank[k][v] for k, v in zip(s.factors, c)))


def _cell_episodes(s: Sweep, cell: tuple[str, ...]) -> pd.DataFrame:
    mask = pd.Series(True, index=s.episodes.index)
    for key, value in zip(s.factors, cell):
        mask &= s.episodes[_column(key)] == value
    return s.episodes[mask]


def _row_key(s: Sweep, cell: tuple[str, ...]) -> str:
    """The cell as cells.csv names it: ``obs=rgb_only, ref=none``."""
    return ", ".join(f"{k}={v}" for k, v in zip(s.factors, cell)) or ALL_RUNS


def paired_difference(a: pd.DataFrame, b: pd.DataFrame) -> PairedDifference:
    """``a`` minus ``b`` over the (task, replicate, case) units both ran (``stats.paired_bootstrap``)."""
    both = pd.concat([a.assign(cell="a"), b.assign(cell="b")], ignore_index=True)
    return paired_bootstrap(paired_units(both, "cell", "a", "b", unit=("task", "replicate", *case_key(both))))


def _delta(s: Sweep, key: str, cell: tuple[str, ...], eps: pd.DataFrame,
           present: set[tuple[str, ...]]) -> tuple[str, PairedDifference | None, pd.DataFrame]:
    """The display text of one Δ cell, its difference, and the episodes of both cells."""
    i = s.factors.index(key)
    base = s.levels[key][0]
    if cell[i] == base:
        return BASELINE, None, eps
    other = (*cell[:i], base, *cell[i + 1:])
    if other not in present:
        return NO_BASELINE, None, eps
    ref = _cell_episodes(s, other)
    d = paired_difference(eps, ref)
    both = pd.concat([eps, ref], ignore_index=True)
    if not d.units:
        return NO_SHARED, d, both
    return f"{fmt_delta(d.diff)} {fmt_interval(d.lo, d.hi)}", d, both


def delta_header(s: Sweep, key: str) -> str:
    return f"\u0394 {key} vs {s.levels[key][0]} (pp)"


def _delta_keys(s: Sweep) -> list[str]:
    return [k for k in s.factors if k != "task"]


def _row(s: Sweep, cell: tuple[str, ...], present: set[tuple[str, ...]]
         ) -> tuple[list[str], dict[str, object], list[CellSource]]:
    """Display cells, CSV record and provenance of one cell."""
    eps = _cell_episodes(s, cell)
    runs = counts_of(eps)
    succ, n = int(runs["successes"].sum()), int(runs["n"].sum())
    key = _row_key(s, cell)
    row = [*(cell or (ALL_RUNS,)), str(len(runs)), fmt_pct_count_ci(succ, n)]
    rec: dict[str, object] = dict(zip(s.factors, cell))
    rec["runs"] = len(runs)
    rec["run_ids"] = ";".join(sorted(str(r) for r in runs["run_id"]))
    count_columns(rec, "test", (succ, n))
    cells = [cell_source(key, SUCCESS, runs)]
    for k in _delta_keys(s):
        text, d, both = _delta(s, k, cell, eps, present)
        row.append(text)
        col = column_name(k)
        rec[f"delta_{col}_vs"] = s.levels[k][0]
        for name, attr in (("pp", "diff"), ("ci_lo", "lo"), ("ci_hi", "hi"), ("units", "units")):
            rec[f"delta_{col}_{name}"] = getattr(d, attr) if d is not None else pd.NA
        if d is not None:
            cells.append(cell_source(key, delta_header(s, k), counts_of(both)))
    return row, rec, cells


def _notes(s: Sweep) -> list[str]:
    varied = ", ".join(f"{k} ({', '.join(s.levels[k])})" for k in s.factors) or "nothing"
    same = ", ".join(f"{k}={v}" for k, v in s.constants.items())
    notes = [f"{s.runs} runs; varied: {varied}" + (f"; the same in every run: {same}." if same else "."),
             *NOTES]
    if "task" in s.factors:
        notes.append(TASK_NOTE)
    return notes


def sweep_table(df: pd.DataFrame, notes: list[str] | None = None) -> Table | None:
    """Test success per combination of the varied keys' levels; None without Test rows."""
    s = describe(df, notes)
    if s.episodes.empty:
        return None
    cells = _cells(s)
    present = set(cells)
    built = [_row(s, c, present) for c in cells]
    header = [*(s.factors or ["Sweep"]), "Runs", SUCCESS, *[delta_header(s, k) for k in _delta_keys(s)]]
    data = pd.DataFrame([rec for _, rec, _ in built])
    for col in ("test_successes", "test_n", "runs", *[c for c in data.columns if c.endswith("_units")]):
        data[col] = data[col].astype("Int64")
    return Table(
        name=NAME,
        caption="Sweep: Test success by every key that varied across the runs.",
        header=header,
        rows=[row for row, _, _ in built],
        data=data,
        align="l" * max(1, len(s.factors)) + "r" * (len(header) - max(1, len(s.factors))),
        notes=_notes(s),
        cells=[c for _, _, cs in built for c in cs],
        row_keys=[_row_key(s, c) for c in cells],
    )
