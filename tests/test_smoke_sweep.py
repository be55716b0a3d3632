"""`clo -m experiment=smoke` gives all three tables and the figure, and the tables count exactly
what the runs' results.parquet files hold (a real sweep, end to end; the session fixture
``smoke`` of conftest.py, shared with tests/test_report_browser.py)."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from clo.job.records import read_results


pytestmark = pytest.mark.slow


def runs(sweep: Path) -> pd.DataFrame:
    """One row per run: identity and the selected generation's Test successes and cases."""
    rows = []
    for rj in sweep.rglob("run.json"):
        meta = json.loads(rj.read_text())
        assert meta["status"] == "done", rj
        df = read_results(rj.parent / "results.parquet")
        for flag in ("selected", "first_executable"):
            test = df[(df["split"] == "test") & df[flag]]
            rows.append({**{k: meta[k] for k in ("task", "task_role", "obs", "ref", "replicate", "method")},
                         "flag": flag, "successes": int(test["success"].sum()), "n": len(test)})
    return pd.DataFrame(rows)


def test_smoke_writes_every_table_and_the_figure(smoke):
    _, written = smoke
    for stem in ("table1_source", "table2_ablation", "table3_transfer"):
        for ext in ("md", "tex", "csv"):
            assert f"{stem}.{ext}" in written, f"{stem}.{ext} missing"
    for ext in ("png", "pdf"):
        assert written[f"fig3_train_validation.{ext}"].stat().st_size > 1000


def test_table_counts_equal_the_results(smoke):
    sweep, written = smoke
    r = runs(sweep)
    src = r[(r.task_role == "source") & (r.ref == "none")]
    t1 = pd.read_csv(written["table1_source.csv"]).set_index("method")
    full = src[src.obs == "full"]
    assert sorted(full.task.unique()) == sorted(["TurnOffSinkFaucet", "OpenDrawer", "PickPlaceCounterToSink",
                                                 "TurnOnMicrowave"])
    for label, flag in (("Iterative (synth)", "selected"), ("First executable (synth)", "first_executable")):
        for task, g in full[full.flag == flag].groupby("task"):
            assert t1.loc[label, f"{task}_successes"] == g.successes.sum(), (label, task)
            assert t1.loc[label, f"{task}_n"] == g.n.sum()

    t2 = pd.read_csv(written["table2_ablation.csv"]).set_index("obs")
    assert {"full", "rgb_only"} <= set(t2.index)
    for (obs, task), g in src[src.flag == "selected"].groupby(["obs", "task"]):
        assert t2.loc[obs, f"{task}_successes"] == g.successes.sum(), (obs, task)

    t3 = pd.read_csv(written["table3_transfer.csv"]).set_index("task")
    tgt = r[(r.task_role == "target") & (r.flag == "selected")]
    assert sorted(tgt.ref.unique()) == ["best4", "initial4", "none"]
    for (task, ref), g in tgt.groupby(["task", "ref"]):
        assert t3.loc[task, f"{ref}_successes"] == g.successes.sum(), (task, ref)
        assert t3.loc[task, f"{ref}_n"] == g.n.sum()
        assert t3.loc[task, f"{ref}_replicates"] == 2
