"""multirun_analysis on runs with no executable policy (counted as 0) and runs not counted
(infrastructure failures, listed)."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest


from multirun_analysis import analyze
from multirun_analysis.__main__ import main

from analysis_sweeps import (IT, ABLATION_N, SOURCE_N, ci, make_run, read_md, source_gens, write_results)


# ------------------------------------------------------------------ no executable policy, runs not counted
def make_nocode_run(run_dir: Path, *, task: str, n: dict[str, int], **kw) -> Path:
    """The layout clo writes when no generation became executable (outcome no_executable_policy):
    failed Train rows, and every Test case as a failed generation-0 row, nothing selected."""
    make_run(run_dir, task=task, n=n, selected=None, first_exec=None,
             successes={("train", 1): 0, ("test", 0): 0}, **kw)
    meta = json.loads((run_dir / "run.json").read_text())
    meta.update(outcome="no_executable_policy", generations=1)
    (run_dir / "run.json").write_text(json.dumps(meta))
    df = pd.read_parquet(run_dir / "results.parquet")
    test = df["split"] == "test"
    df.loc[test, "error_kind"] = "no_executable_policy"
    df.loc[test, "error"] = "[no_executable_policy] no generation produced an executable policy"
    write_results(run_dir / "results.parquet", df)
    return run_dir


def test_no_code_runs_count_zero_in_tables_2_and_3(ablation_sweep: Path, transfer_sweep: Path,
                                                   tmp_path: Path) -> None:
    make_nocode_run(ablation_sweep / "80", task="OpenDrawer", obs="no_contact", experiment="table2_ablation",
                    n=ABLATION_N)
    make_nocode_run(ablation_sweep / "81", task="OpenDrawer", obs="full", experiment="table2_ablation",
                    replicate=1, n=ABLATION_N)
    make_nocode_run(transfer_sweep / "80", task="CloseDrawer", ref="best4", replicate=3, role="target",
                    experiment="table3_transfer", n={"train": 5, "test": 10})
    out = tmp_path / "o"
    analyze([ablation_sweep, transfer_sweep], out, warn=None)
    t2 = pd.read_csv(out / "table2_ablation.csv").set_index("obs")
    assert (t2.loc["no_contact", "OpenDrawer_successes"], t2.loc["no_contact", "OpenDrawer_n"]) == (0, 10)
    assert (t2.loc["full", "OpenDrawer_successes"], t2.loc["full", "OpenDrawer_n"]) == (9, 20)
    rows = {r[1]: r for r in read_md(out / "table3_transfer.md")[1:] if r[1]}
    assert rows["CloseDrawer"][3] == f"37.5 \u00b1 47.9 (15/40) {ci(15, 40)}"      # replicates 100, 0, 50 and 0 (no code)
    runs = pd.read_csv(out / "runs.csv").set_index("run_dir")
    assert runs.loc[str(ablation_sweep / "80"), "outcome"] == "no_executable_policy"
    assert runs.loc[str(ablation_sweep / "80"), "test_n"] == 10
    fig = pd.read_csv(out / "fig3_train_validation.csv")   # Train rows of the no-code run are drawn too
    assert not fig.empty
    assert read_md(out / "runs_not_counted.md")[1][0] == "none"


def test_runs_not_counted_table(source_sweep: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # a job Hydra started whose run never began (e.g. a missing API key): .hydra/ but no run.json
    job = source_sweep / "7"
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "config.yaml").write_text(
        "task:\n  name: TurnOnMicrowave\nobs:\n  option: full\nref:\n  name: none\nmodel:\n  name: openai\n")
    # a run that failed before this fix because its agent wrote no executable code
    make_run(source_sweep / "8", task="OpenDrawer", selected=None, status="failed", n=SOURCE_N,
             successes=source_gens([0], [0], [0]))
    meta = json.loads((source_sweep / "8" / "run.json").read_text())
    meta["error"] = "RuntimeError: no generation produced an executable policy; see generations/*/x.json"
    (source_sweep / "8" / "run.json").write_text(json.dumps(meta))
    assert main([str(source_sweep), "--no-reported"]) == 0
    printed = capsys.readouterr().out
    out = source_sweep / "analysis"
    rows = {r[0]: r[1:] for r in read_md(out / "runs_not_counted.md")[1:]}
    assert set(rows) == {str(source_sweep / d) for d in ("3", "7", "8", "10")}
    no_pid = "status running and run.json has no process id: interrupted, or still running"
    assert rows[str(source_sweep / "3")][4:] == ["synth", "running", no_pid]
    # the agent a Hydra config without an agent node implies: an LLM model= runs the tools scaffold
    assert rows[str(source_sweep / "7")][:6] == ["TurnOnMicrowave", "full", "none", "openai", "tools", "not started"]
    assert rows[str(source_sweep / "8")][5] == "failed"
    assert "rerun the same command in this directory" in rows[str(source_sweep / "8")][6]
    assert rows[str(source_sweep / "10")][4:] == ["synth", "done", "results.parquet missing"]
    assert "4 of 6 run directories not counted" in (out / "runs_not_counted.md").read_text()
    assert str(source_sweep / "7") in printed and "Runs not counted" in printed
    csv = pd.read_csv(out / "runs_not_counted.csv")
    assert list(csv.columns) == ["run_dir", "task", "obs", "ref", "model", "agent", "method", "experiment",
                                 "status", "reason"] and len(csv) == 4
    # Table I is unchanged by them
    t1 = pd.read_csv(out / "table1_source.csv").set_index("method")
    assert t1.loc[IT, "OpenDrawer_successes"] == 17
    assert t1.loc[IT, "OpenDrawer_n"] == 30


def test_runs_not_counted_says_none(ablation_sweep: Path, tmp_path: Path) -> None:
    analyze([ablation_sweep], tmp_path / "o", warn=None)
    md = (tmp_path / "o" / "runs_not_counted.md").read_text()
    assert read_md(tmp_path / "o" / "runs_not_counted.md")[1][0] == "none"
    assert "none: all 6 run directories found were counted." in md
    csv = pd.read_csv(tmp_path / "o" / "runs_not_counted.csv")
    assert csv.empty and "reason" in csv.columns
