"""Uncertainty for success rates: Wilson intervals and paired (stratified) bootstrap differences.

Success is a Bernoulli outcome per Test episode, so a rate gets a Wilson score interval (it stays
inside [0, 100] and behaves at 0/n and n/n, unlike the normal approximation). A difference
between two conditions that ran on the same cases (Table III's best4 - none, Table II's
condition - Full) is paired: the bootstrap resamples paired units (one unit = one (replicate,
case) of one task, both conditions' outcomes together), within each task, and recomputes the
macro-average difference, so the interval reflects case-to-case variation and not the pairing
noise the design removed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

Z95 = 1.959963984540054
BOOTSTRAP_DRAWS = 10_000
BOOTSTRAP_SEED = 0


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for ``successes``/``n``, in percent; (nan, nan) when n is 0."""
    if not n:
        return math.nan, math.nan
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return 100.0 * max(0.0, centre - half), 100.0 * min(1.0, centre + half)


def fmt_interval(lo: float, hi: float) -> str:
    """Compact ``[lo, hi]`` (no decimals) for Markdown cells; empty when undefined."""
    if math.isnan(lo) or math.isnan(hi):
        return ""
    return f"[{lo:.0f}, {hi:.0f}]"


@dataclass(frozen=True)
class PairedDifference:
    """Macro-average difference (a - b, percentage points) with its bootstrap 95% interval."""

    diff: float
    lo: float
    hi: float
    units: int    # paired (task, replicate, case) units
    strata: int   # tasks


def paired_bootstrap(pairs: pd.DataFrame, draws: int = BOOTSTRAP_DRAWS,
                     seed: int = BOOTSTRAP_SEED) -> PairedDifference:
    """Bootstrap of the macro-average over ``task`` of mean(a) - mean(b).

    ``pairs`` has one row per paired unit with columns ``task``, ``a`` and ``b`` (0/1 or bool
    outcomes of the two conditions on the same case). Units are resampled with replacement
    within each task; the interval is the 2.5/97.5 percentile of the resampled statistic.
    """
    if pairs.empty:
        return PairedDifference(math.nan, math.nan, math.nan, 0, 0)
    rng = np.random.default_rng(seed)
    per_task_obs, per_task_boot = [], []
    for _, g in pairs.groupby("task", sort=True):
        d = g["a"].to_numpy(dtype=float) - g["b"].to_numpy(dtype=float)
        per_task_obs.append(d.mean())
        idx = rng.integers(0, len(d), size=(draws, len(d)))
        per_task_boot.append(d[idx].mean(axis=1))
    boot = 100.0 * np.mean(per_task_boot, axis=0)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return PairedDifference(100.0 * float(np.mean(per_task_obs)), float(lo), float(hi),
                            len(pairs), len(per_task_obs))


def paired_units(episodes: pd.DataFrame, column: str, a: str, b: str,
                 unit: tuple[str, ...] = ("task", "replicate", "case_id")) -> pd.DataFrame:
    """Pair the outcomes of conditions ``a`` and ``b`` of ``column`` on shared units.

    ``episodes`` has one row per (condition, unit) with a boolean ``success``; units only one
    condition ran are dropped (a partial sweep compares like with like).
    """
    keep = episodes[episodes[column].isin([a, b])]
    wide = keep.pivot_table(index=list(unit), columns=column, values="success", aggfunc="max")
    if a not in wide.columns or b not in wide.columns:
        return pd.DataFrame(columns=[*unit, "a", "b"])
    wide = wide[[a, b]].dropna().reset_index()
    return wide.rename(columns={a: "a", b: "b"})[[*unit, "a", "b"]]


def replicates_differ(values: pd.Series) -> bool:
    """Whether a spread across replicates means anything: more than one value, not all equal."""
    v = values.dropna()
    return len(v) > 1 and bool((v != v.iloc[0]).any())
