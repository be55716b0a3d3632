"""The analysis keeps coding-agent scaffolds (``agent=``) apart: one model under two scaffolds gives
two rows in every table; runs recorded before runs named their agent still load (synthetic run
directories from tests/test_analysis.py's make_run, which writes no ``agent``)."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from clo.config import job_config
from clo.job.records import RESULT_COLUMNS
from multirun_analysis import analyze, load_runs
from test_analysis import ABLATION_N, SOURCE_N, make_run, read_md, source_gens

GPT = "gpt-4o"
MINI, TOOLS = f"{GPT}; mini-swe-agent", f"{GPT}; tools"
MINI_TARGET = "clo.agents.mini_swe.agent.MiniSweAgent"


def as_agent(run_dir: Path, agent: str | None, model: str = "openai_compatible", model_id: str = GPT,
             llm_calls: int = 0) -> Path:
    """Rewrite a synthetic run as one of ``model=model agent=agent`` whose Hydra config names
    ``model_id``; ``agent=None`` leaves it out of both files (a run recorded before runs named it)."""
    info = json.loads((run_dir / "run.json").read_text())
    info["model"] = model
    if agent is not None:
        info["agent"] = agent
    (run_dir / "run.json").write_text(json.dumps(info))
    df = pd.read_parquet(run_dir / "results.parquet").assign(model=model)
    if agent is not None:
        df = df.assign(agent=agent)
    df.loc[df["split"].isin(["train", "val"]), "llm_calls"] = llm_calls
    df.to_parquet(run_dir / "results.parquet", index=False)
    (run_dir / ".hydra").mkdir(exist_ok=True)
    (run_dir / ".hydra" / "config.yaml").write_text(f"model:\n  name: {model}\n  model: {model_id}\n")
    return run_dir


def by_label(path: Path, key: int = 0) -> dict[str, list[str]]:
    return {r[key]: r for r in read_md(path)[1:]}


def test_identity_and_results_rows_name_the_agent(compose) -> None:
    from clo.method.setup import identity

    assert RESULT_COLUMNS.index("agent") < RESULT_COLUMNS.index("generation")  # an identity column
    for overrides, agent in (([], "synth"), (["model=openai_compatible"], "tools"),
                             (["model=openai_compatible", "agent=mini_swe_agent"], "mini_swe_agent")):
        got = identity(job_config(compose(overrides)), "r")
        assert got["agent"] == agent and list(got) == RESULT_COLUMNS[:RESULT_COLUMNS.index("generation")]


def source_pair(root: Path, experiment: str = "table1_source", **kw) -> tuple[Path, Path]:
    """OpenDrawer by gpt-4o under tools (selected 12/30) and under mini-swe-agent (selected 21/30)."""
    tools = as_agent(make_run(root / "0", task="OpenDrawer", selected=2, n=SOURCE_N, experiment=experiment,
                              successes=source_gens([1, 2], [1, 2], [3, 12]), **kw), "tools", llm_calls=3)
    mini = as_agent(make_run(root / "1", task="OpenDrawer", selected=2, n=SOURCE_N, experiment=experiment,
                             successes=source_gens([4, 6], [3, 5], [9, 21]), **kw), "mini_swe_agent", llm_calls=5)
    return tools, mini


def test_same_model_two_agents_are_two_rows_of_table1(tmp_path: Path) -> None:
    tools, mini = source_pair(tmp_path / "s")
    out = tmp_path / "o"
    analyze([tmp_path / "s"], out, warn=None, reported=False)
    rows = by_label(out / "table1_source.md")
    assert list(rows) == [f"Iterative ({MINI})", f"First executable ({MINI})", f"Iterative ({TOOLS})",
                          f"First executable ({TOOLS})"]
    assert rows[f"Iterative ({MINI})"][1].startswith("70.0 (21/30)")
    assert rows[f"Iterative ({TOOLS})"][1].startswith("40.0 (12/30)")
    assert rows[f"First executable ({MINI})"][1].startswith("30.0 (9/30)")
    csv = pd.read_csv(out / "table1_source.csv").set_index("method")
    assert csv.loc[f"Iterative ({MINI})", ["model", "agent"]].tolist() == [GPT, "mini_swe_agent"]
    assert csv.loc[f"Iterative ({TOOLS})", ["model", "agent"]].tolist() == [GPT, "tools"]
    cells = pd.read_csv(out / "cells.csv").set_index(["table", "row", "column"])
    for run, label in ((mini, MINI), (tools, TOOLS)):
        run_id = json.loads((run / "run.json").read_text())["run_id"]
        assert cells.loc[("table1_source", f"Iterative ({label})", "OpenDrawer"), "run_ids"] == run_id
    # Fig. 3: one curve per scaffold, not their pool
    fig = pd.read_csv(out / "fig3_train_validation.csv")
    train1 = fig[(fig["split"] == "train") & (fig["generation"] == 1)].set_index("agent")["successes"]
    assert train1.to_dict() == {"mini_swe_agent": 4, "tools": 1}
    # LLM usage: one row per scaffold (each run: 2 generations, one session total each)
    usage = pd.read_csv(out / "llm_usage.csv").set_index("agent")
    assert usage.loc["tools", "llm_calls"] == 3 * 2 and usage.loc["mini_swe_agent", "llm_calls"] == 5 * 2
    runs = pd.read_csv(out / "runs.csv").set_index("run_dir")
    assert runs.loc[str(mini), "agent"] == "mini_swe_agent"


def test_same_model_two_agents_are_two_blocks_of_tables_2_and_3(tmp_path: Path) -> None:
    t = tmp_path / "t"
    plan = [("tools", "none", 3), ("tools", "best4", 5), ("mini_swe_agent", "none", 6), ("mini_swe_agent", "best4", 9)]
    for job, (agent, ref, k) in enumerate(plan):
        as_agent(make_run(t / str(job), task="CloseDrawer", ref=ref, role="target", experiment="table3_transfer",
                          selected=2, n={"train": 5, "test": 10},
                          successes={("train", 1): 1, ("train", 2): 2, ("test", 1): 0, ("test", 2): k}), agent)
    a = tmp_path / "a"
    for job, (agent, obs, k) in enumerate([("tools", "full", 8), ("tools", "rgb_only", 2),
                                           ("mini_swe_agent", "full", 6), ("mini_swe_agent", "rgb_only", 5)]):
        as_agent(make_run(a / str(job), task="OpenDrawer", obs=obs, experiment="table2_ablation", selected=1,
                          n=ABLATION_N, successes=source_gens([1], [1], [k])), agent)
    out = tmp_path / "o"
    analyze([t, a], out, warn=None)
    t3 = by_label(out / "table3_transfer.md", key=1)
    assert t3[f"Iterative ({MINI}): CloseDrawer"][2:] == [
        "60.0 \u00b1 n/a (6/10) [31, 83]", "90.0 \u00b1 n/a (9/10) [60, 98]"]
    assert t3[f"Iterative ({TOOLS}): CloseDrawer"][2:] == [
        "30.0 \u00b1 n/a (3/10) [11, 60]", "50.0 \u00b1 n/a (5/10) [24, 76]"]
    reps = pd.read_csv(out / "table3_transfer_replicates.csv")
    assert set(zip(reps["agent"], reps["ref"], reps["successes"])) >= {
        ("tools", "none", 3), ("tools", "best4", 5), ("mini_swe_agent", "none", 6), ("mini_swe_agent", "best4", 9)}
    diff = pd.read_csv(out / "table3_transfer_differences.csv")
    close = diff[(diff["task"] == "CloseDrawer")].set_index("agent")["diff_pp"]
    assert close.to_dict() == {"mini_swe_agent": 30.0, "tools": 20.0}
    t2 = pd.read_csv(out / "table2_ablation.csv").set_index("label")
    assert t2.loc[f"RGB only, Iterative ({MINI})", "delta_full_pp"] == -10.0
    assert t2.loc[f"RGB only, Iterative ({TOOLS})", "delta_full_pp"] == -60.0


def test_runs_without_agent_still_load_with_the_agent_their_model_implies(tmp_path: Path) -> None:
    s = tmp_path / "s"
    synth = make_run(s / "0", task="OpenDrawer", selected=1, n=SOURCE_N, successes=source_gens([1], [1], [7]))
    old_llm = as_agent(make_run(s / "1", task="OpenDrawer", selected=1, n=SOURCE_N,
                                successes=source_gens([1], [1], [4])), None)
    replay = as_agent(make_run(s / "2", task="OpenDrawer", selected=1, n=SOURCE_N,
                               successes=source_gens([1], [1], [2])), None, model="replay", model_id="replay")
    # an agent only in run.json (results.parquet from before the column) is taken from there
    mini = make_run(s / "3", task="OpenDrawer", selected=1, n=SOURCE_N, successes=source_gens([1], [1], [9]))
    as_agent(mini, None)
    info = json.loads((mini / "run.json").read_text())
    (mini / "run.json").write_text(json.dumps({**info, "agent": "mini_swe_agent"}))
    assert "agent" not in pd.read_parquet(synth / "results.parquet").columns
    df, skipped = load_runs([s])
    assert not skipped
    got = df.groupby("run_dir")["agent"].agg(set).to_dict()
    assert got == {str(synth): {"synth"}, str(old_llm): {"tools"}, str(replay): {"replay"},
                   str(mini): {"mini_swe_agent"}}
    out = tmp_path / "o"
    analyze([s], out, warn=None, reported=False)
    # synth's and replay's labels are unchanged: their model implies the agent
    assert list(by_label(out / "table1_source.md")) == [
        f"Iterative ({MINI})", f"First executable ({MINI})", f"Iterative ({TOOLS})", f"First executable ({TOOLS})",
        "Iterative (synth)", "First executable (synth)", "Replay (demos; open-loop probe)"]


def test_runs_not_counted_name_their_agent(tmp_path: Path) -> None:
    s = tmp_path / "s"
    make_run(s / "0", task="OpenDrawer", selected=1, n=SOURCE_N, successes=source_gens([1], [1], [7]))
    failed = as_agent(make_run(s / "1", task="OpenDrawer", selected=1, status="failed", n=SOURCE_N,
                               successes=source_gens([1], [1], [1])), "mini_swe_agent")
    job = s / "2"  # a job whose run never started; its Hydra config names the agent's class
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "config.yaml").write_text(
        f"task:\n  name: OpenDrawer\nmodel:\n  name: openai_compatible\nagent:\n  _target_: {MINI_TARGET}\n")
    out = tmp_path / "o"
    analyze([s], out, warn=None)
    csv = pd.read_csv(out / "runs_not_counted.csv").set_index("run_dir")
    assert csv.loc[str(failed), "agent"] == "mini_swe_agent" and csv.loc[str(job), "agent"] == "mini_swe_agent"
    rows = by_label(out / "runs_not_counted.md")
    assert rows[str(job)][4:7] == ["openai_compatible", "mini_swe_agent", "not started"]
