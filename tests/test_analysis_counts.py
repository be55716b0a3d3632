"""multirun_analysis counts: branches in archived policies and LLM usage per generation."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from clo.job.records import read_results

import multirun_analysis
from multirun_analysis import analyze, count_source
from multirun_analysis.__main__ import main

from analysis_sweeps import (IT, FE, SOURCE_N, make_run, read_md, source_gens, write_results)


# ------------------------------------------------------------------ branch counts
POLICY = '''\
S = "if x: pass"
T = """
if inside_a_docstring:
    pass
"""


def act(x):
    if x > 1:
        y = 1
    elif x > 0:
        y = 2
    elif x < -5:
        y = 3
    else:
        if x == -1:
            y = 4
        else:
            y = 5
    z = 1 if x else 2
    w = [i for i in range(3) if i]
    # if in a comment
    return y, z, w
'''
HELPER = "def f(a):\n    if a:\n        if not a:\n            return 1\n    return 0\n"
TEST_FILE = "def test_x():\n    if True:\n        pass\n    if False:\n        pass\n"


def test_count_source() -> None:
    c = count_source(POLICY)
    assert (c.ifs, c.elifs, c.total) == (2, 2, 4)
    assert count_source(HELPER).total == 2


def make_archive(root: Path) -> Path:
    (root / "manifest.json").parent.mkdir(parents=True, exist_ok=True)
    (root / "manifest.json").write_text(json.dumps({"tasks": ["OpenDrawer", "TurnOnMicrowave"]}))
    drawer = root / "OpenDrawer" / "policy"
    (drawer / "helpers").mkdir(parents=True)
    (drawer / "tests").mkdir()
    (drawer / "policy.py").write_text(POLICY)
    (drawer / "helpers" / "util.py").write_text(HELPER)
    (drawer / "test_policy.py").write_text(TEST_FILE)
    (drawer / "policy_test.py").write_text(TEST_FILE)
    (drawer / "tests" / "helper.py").write_text(TEST_FILE)
    (drawer / "notes.txt").write_text("if x: pass\n")
    micro = root / "TurnOnMicrowave" / "policy"
    micro.mkdir(parents=True)
    (micro / "policy.py").write_text("def g(a):\n    if a:\n        return 1\n"
                                     "    elif not a:\n        return 2\n")
    return root


def test_branch_counts_cli(source_sweep: Path, tmp_path: Path,
                           capsys: pytest.CaptureFixture[str]) -> None:
    archive = make_archive(tmp_path / "archives" / "best4")
    out = tmp_path / "o"
    assert main([str(source_sweep), "--out", str(out), "--archive", str(archive)]) == 0
    csv = pd.read_csv(out / "branch_counts.csv").set_index("implementation")
    assert csv.loc["OpenDrawer", "files"] == 2
    assert (csv.loc["OpenDrawer", "if"], csv.loc["OpenDrawer", "elif"]) == (4, 2)
    assert csv.loc["OpenDrawer", "if_elif"] == 6
    assert csv.loc["TurnOnMicrowave", "if_elif"] == 2
    assert csv.loc["Total", "if_elif"] == 8
    assert set(csv["archive"]) == {"best4"}
    md = read_md(out / "branch_counts.md")
    assert ["best4", "Total", "3", "5", "3", "8"] in md
    assert r"\toprule" in (out / "branch_counts.tex").read_text()
    assert str(out / "branch_counts.csv") in capsys.readouterr().out


def test_a_sweeps_archives_are_found_per_writer_and_replicate(tmp_path: Path) -> None:
    """Without --archive, the archives inside a sweep directory are counted wherever the writer
    and replicate put them (archives/<writer>/r<replicate>/<kind>/), each labelled by its path
    below the folder the archives share."""
    from multirun_analysis.branches import branch_table
    from multirun_analysis.report import found_archives

    versions = [tmp_path / "archives" / "synth" / f"r{r}" for r in (0, 1)]
    for version in versions:
        for kind in ("initial4", "best4"):
            make_archive(version / kind)
            (version / kind / "manifest.json").write_text('{"tasks": {}}')
    (tmp_path / "0_OpenDrawer_full_none_r0" / "generations").mkdir(parents=True)  # a run: no archive
    found = found_archives([tmp_path])
    assert found == [v / k for k in ("initial4", "best4") for v in versions]
    labels = set(branch_table(found).data["archive"])
    assert labels == {f"r{r}/{k}" for r in (0, 1) for k in ("initial4", "best4")}


def test_package_exports() -> None:
    assert callable(multirun_analysis.analyze) and callable(multirun_analysis.load_runs)


def test_run_without_flagged_rows_counts_zero(source_sweep: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    # never executable: no generation selected or first-executable, 30 Test cases all fail
    make_run(source_sweep / "6", task="OpenDrawer", selected=None, first_exec=None,
             replicate=2, n=SOURCE_N, successes=source_gens([0, 0], [0, 0], [4, 4]))
    out = tmp_path / "o"
    assert main([str(source_sweep), "--out", str(out), "--no-reported"]) == 0
    assert "no Test rows with selected; counted as 0/30" in capsys.readouterr().out
    csv = pd.read_csv(out / "table1_source.csv").set_index("method")
    assert csv.loc[IT, "OpenDrawer_successes"] == 17
    assert csv.loc[IT, "OpenDrawer_n"] == 60
    assert csv.loc[FE, "OpenDrawer_n"] == 60


def test_llm_usage_counts_each_generation_once(source_sweep: Path, tmp_path: Path) -> None:
    run = source_sweep / "0"
    df = read_results(run / "results.parquet")
    # an LLM agent's session totals are repeated on every Train/Validation row of its generation
    per_gen = {1: (3, 100, 0.5), 2: (5, 200, 1.0), 3: (7, 300, 1.5)}
    for col, k in (("llm_calls", 0), ("prompt_tokens", 1), ("cost_usd", 2)):
        df[col] = [per_gen[g][k] if s in ("train", "val") else 0 for g, s in zip(df.generation, df.split)]
    write_results(run / "results.parquet", df)
    out = tmp_path / "o"
    analyze([source_sweep], out, warn=None)
    usage = pd.read_csv(out / "llm_usage.csv").set_index("task")
    task = df.task.iloc[0]
    assert usage.loc[task, "llm_calls"] == 15 and usage.loc[task, "prompt_tokens"] == 600
    assert usage.loc[task, "cost_usd"] == pytest.approx(3.0) and usage.loc[task, "runs"] == 1
