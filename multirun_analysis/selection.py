"""Which rows a table uses, and Test successes counted per run and pooled per task."""

from __future__ import annotations

import math

import pandas as pd

from clo.job.records import NO_EXECUTABLE

from .catalog import PROBES, TABLE_EXPERIMENTS
from .render import pct
from .stats import wilson

Counts = dict[str, tuple[int, int]]  # task -> (successes, n)

RUN_META: list[str] = [
    "run_dir", "run_id", "experiment", "task", "task_role", "obs", "ref", "model", "agent", "model_id",
    "model_label", "method", "replicate",
]


def prefer_experiment(df: pd.DataFrame, experiment: str) -> pd.DataFrame:
    """Only the rows of ``experiment`` when there are any, else all rows."""
    mask = df["experiment"] == experiment
    return df[mask] if mask.any() else df


def prefer_source(df: pd.DataFrame) -> pd.DataFrame:
    """Only the source tasks' rows when there are any (a sweep that also ran target tasks without
    references keeps those out of Tables I and II), else all rows."""
    mask = df["task_role"] == "source"
    return df[mask] if mask.any() else df


def without_probes(df: pd.DataFrame) -> pd.DataFrame:
    """The rows of coding models only (the probes' runs are Table I rows of their own)."""
    return df[~df["model"].isin(list(PROBES))]


def source_candidates(df: pd.DataFrame, method: str = "iterative") -> pd.DataFrame:
    """Rows behind Table I and Fig. 3: ``method``, obs full, ref none, source tasks where present
    (table1_source preferred). The transfer experiment's runs are left out: its ref=none runs
    are Table III's "No reference" column on target tasks, not source policies."""
    base = df[(df["method"] == method) & (df["obs"] == "full") & (df["ref"] == "none")
              & (df["experiment"] != TABLE_EXPERIMENTS["table3"])]
    return prefer_source(prefer_experiment(base, TABLE_EXPERIMENTS["table1"]))


def _unflagged_note(run_dir: str, g: pd.DataFrame, flag: str | None, n: int) -> str:
    outcome = str(g["outcome"].iloc[0]) if "outcome" in g.columns else ""
    if outcome == NO_EXECUTABLE:
        return f"{run_dir}: no executable policy (outcome {outcome}); counted as 0/{n}"
    return f"{run_dir}: no Test rows with {flag}; counted as 0/{n}"


def case_key(df: pd.DataFrame) -> list[str]:
    """The columns that identify a Test case: its id and its seed (clo's replicates reuse the ids
    and draw their own scenes by seed); the id alone where the results have no seed."""
    return ["case_id", "seed"] if "seed" in df.columns else ["case_id"]


def test_episodes(df: pd.DataFrame, flag: str | None,
                  notes: list[str] | None = None) -> pd.DataFrame:
    """The Test episodes a table counts: one row per results row (``RUN_META``, ``case_id``,
    ``seed`` where the results have it, ``success``) where ``flag`` holds (``flag=None``: every Test row).

    A run with Test rows but none flagged (no selected or no executable generation: run.json
    outcome ``no_executable_policy``, whose Test rows are all failures) contributes one failed
    episode per distinct Test case. Runs without Test rows are left out (and noted).
    """
    test = df[df["split"] == "test"]
    columns = [*RUN_META, *case_key(test), "success"]
    parts: list[pd.DataFrame] = []
    for run_dir, g in test.groupby("run_dir", sort=False):
        chosen = g if flag is None else g[g[flag]]
        if chosen.empty:
            chosen = g.drop_duplicates("case_id").assign(success=False)
            if notes is not None:
                notes.append(_unflagged_note(str(run_dir), g, flag, len(chosen)))
        parts.append(chosen[columns])
    if notes is not None:
        for run_dir in sorted(set(df["run_dir"]) - set(test["run_dir"])):
            notes.append(f"{run_dir}: no Test rows; not counted")
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=columns)


def per_run_counts(df: pd.DataFrame, flag: str | None,
                   notes: list[str] | None = None) -> pd.DataFrame:
    """One row per run: Test ``successes`` and ``n`` over the episodes ``test_episodes`` counts."""
    return counts_of(test_episodes(df, flag, notes))


def counts_of(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per-run counts (``RUN_META``, ``successes``, ``n``) of a ``test_episodes`` frame."""
    if episodes.empty:
        return pd.DataFrame(columns=[*RUN_META, "successes", "n"])
    g = episodes.groupby("run_dir", sort=False)
    runs = g[RUN_META[1:]].first()
    runs["successes"] = g["success"].sum().astype(int)
    runs["n"] = g["success"].size()
    return runs.reset_index()[[*RUN_META, "successes", "n"]]


def pooled(runs: pd.DataFrame, by: str = "task") -> Counts:
    """Successes and n summed over runs, per value of ``by``."""
    if runs.empty:
        return {}
    g = runs.groupby(by)[["successes", "n"]].sum()
    return {str(k): (int(r["successes"]), int(r["n"])) for k, r in g.iterrows()}


def macro(counts: Counts) -> float:
    """Mean over tasks of the success percentage (each task weighs the same)."""
    values = [pct(s, n) for s, n in counts.values() if n]
    return sum(values) / len(values) if values else math.nan


def count_columns(record: dict[str, object], prefix: str, c: tuple[int, int] | None) -> None:
    """``PREFIX_successes``, ``PREFIX_n``, ``PREFIX_pct`` and its Wilson 95% interval
    ``PREFIX_ci_lo``/``PREFIX_ci_hi`` (percent) of a CSV record (NA when absent)."""
    record[f"{prefix}_successes"] = c[0] if c else pd.NA
    record[f"{prefix}_n"] = c[1] if c else pd.NA
    record[f"{prefix}_pct"] = pct(*c) if c else math.nan
    record[f"{prefix}_ci_lo"], record[f"{prefix}_ci_hi"] = wilson(*c) if c else (math.nan, math.nan)


def summed(counts: Counts) -> tuple[int, int]:
    """Successes and n summed over tasks (the counts behind a Mean cell's interval)."""
    return sum(s for s, _ in counts.values()), sum(n for _, n in counts.values())


def int_columns(frame: pd.DataFrame) -> pd.DataFrame:
    """Count columns as nullable integers (so the CSV writes 17, not 17.0)."""
    for col in frame.columns:
        if col.endswith(("_successes", "_n", "_replicates")):
            frame[col] = frame[col].astype("Int64")
    return frame
