"""Intervals and paired bootstrap of multirun_analysis.stats on inputs with known answers."""
import math

import pandas as pd
import pytest

from multirun_analysis.stats import (
    fmt_interval, paired_bootstrap, paired_units, replicates_differ, wilson,
)


@pytest.mark.parametrize("s,n,lo,hi", [
    (17, 30, 39.2, 72.6),   # textbook values (Wilson 1927 / Newcombe 1998 style)
    (0, 10, 0.0, 27.8),
    (10, 10, 72.2, 100.0),
    (81, 263, 25.5, 36.6),  # Newcombe (1998) example 1: 0.2553-0.3662
])
def test_wilson_matches_known_intervals(s, n, lo, hi):
    got = wilson(s, n)
    assert got[0] == pytest.approx(lo, abs=0.1) and got[1] == pytest.approx(hi, abs=0.1)


def test_wilson_undefined_without_cases():
    lo, hi = wilson(0, 0)
    assert math.isnan(lo) and math.isnan(hi) and fmt_interval(lo, hi) == ""
    assert fmt_interval(*wilson(17, 30)) == "[39, 73]"


def _pairs(task, a, b):
    return pd.DataFrame({"task": task, "a": a, "b": b})


def test_paired_bootstrap_identical_conditions_give_a_zero_width_interval():
    d = paired_bootstrap(_pairs(["t"] * 20, [1, 0] * 10, [1, 0] * 10), draws=500)
    assert (d.diff, d.lo, d.hi) == (0.0, 0.0, 0.0) and d.units == 20 and d.strata == 1


def test_paired_bootstrap_detects_a_consistent_gain_and_macro_averages_tasks():
    # task x: a wins on 10 of 10 paired cases (+100 pp); task y: no difference (0 pp)
    pairs = pd.concat([_pairs(["x"] * 10, [1] * 10, [0] * 10),
                       _pairs(["y"] * 10, [1, 0] * 5, [1, 0] * 5)])
    d = paired_bootstrap(pairs, draws=2000)
    assert d.diff == pytest.approx(50.0)
    assert d.lo == pytest.approx(50.0) and d.hi == pytest.approx(50.0)  # no variance in either task


def test_paired_bootstrap_interval_covers_the_estimate_and_is_reproducible():
    a = [1, 1, 0, 1, 0, 1, 1, 0, 1, 1]
    b = [0, 1, 0, 0, 0, 1, 0, 0, 1, 0]
    d1, d2 = (paired_bootstrap(_pairs(["t"] * 10, a, b), draws=3000) for _ in range(2))
    assert d1 == d2
    assert d1.diff == pytest.approx(40.0) and d1.lo < 40.0 < d1.hi and d1.lo >= 0.0


def test_paired_units_keeps_only_cases_both_conditions_ran():
    ep = pd.DataFrame({
        "task": ["t"] * 5, "replicate": [0, 0, 0, 1, 1], "case_id": [1, 2, 1, 1, 3],
        "ref": ["none", "none", "best4", "best4", "none"],
        "success": [True, False, True, False, True],
    })
    pairs = paired_units(ep, "ref", "best4", "none")
    assert pairs[["replicate", "case_id"]].values.tolist() == [[0, 1]]
    assert pairs[["a", "b"]].values.tolist() == [[1.0, 1.0]]


def test_replicates_differ():
    assert not replicates_differ(pd.Series([40.0, 40.0, 40.0]))
    assert not replicates_differ(pd.Series([40.0]))
    assert replicates_differ(pd.Series([40.0, 50.0]))
