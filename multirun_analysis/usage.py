"""LLM usage per method, model, agent and task: calls, tokens and cost (written only when any run used an LLM).

Rows of ``method=iterative`` carry their generation's agent-session totals on each Train and
Validation row (results.parquet), so a run's usage is the sum over generations of one such row;
``method=online`` rows carry each episode's own usage, so a run's usage is their sum.
"""
from __future__ import annotations

import pandas as pd

from clo.job.records import RESULT_COLUMNS

from .catalog import SCAFFOLD_FREE_METHODS
from .render import Table

# results.parquet's LLM usage columns: the last of clo's RESULT_COLUMNS, from "llm_calls" on.
USAGE: list[str] = RESULT_COLUMNS[RESULT_COLUMNS.index("llm_calls"):]


def per_run_usage(df: pd.DataFrame) -> pd.DataFrame:
    """One row per run: method, model, agent (scaffold; "" for a method that runs none), task and its
    LLM usage totals."""
    if not set(USAGE) <= set(df.columns) or df.empty:
        return pd.DataFrame(columns=["run_dir", "method", "model", "agent", "task", "episodes", *USAGE])
    parts = []
    it = df[(df["method"] != "online") & df["split"].isin(["train", "val"])]
    if not it.empty:
        gen = it.groupby(["run_dir", "generation"], as_index=False).first()
        parts.append(gen.groupby("run_dir", as_index=False).agg(
            method=("method", "first"), model=("model", "first"), agent=("agent", "first"), task=("task", "first"),
            **{c: (c, "sum") for c in USAGE}).assign(episodes=0))
    on = df[(df["method"] == "online") & (df["split"] == "test")]
    if not on.empty:
        parts.append(on.groupby("run_dir", as_index=False).agg(
            method=("method", "first"), model=("model", "first"), agent=("agent", "first"), task=("task", "first"),
            episodes=("case_id", "size"), **{c: (c, "sum") for c in USAGE}))
    if not parts:
        return pd.DataFrame()
    runs = pd.concat(parts, ignore_index=True)
    runs["agent"] = runs["agent"].where(~runs["method"].isin(list(SCAFFOLD_FREE_METHODS)), "")
    return runs


def usage_table(df: pd.DataFrame) -> Table | None:
    runs = per_run_usage(df)
    if runs.empty or not (runs["llm_calls"] > 0).any():
        return None
    g = runs.groupby(["method", "model", "agent", "task"], as_index=False).agg(
        runs=("run_dir", "size"), episodes=("episodes", "sum"), **{c: (c, "sum") for c in USAGE})
    g["tokens"] = g["prompt_tokens"] + g["completion_tokens"]
    g["calls_per_run"] = g["llm_calls"] / g["runs"]
    g["cost_usd_per_run"] = g["cost_usd"] / g["runs"]
    g["calls_per_episode"] = g["llm_calls"].where(g["episodes"] > 0) / g["episodes"].where(g["episodes"] > 0)
    rows = [[r.method, r.model, r.agent, r.task, str(r.runs), f"{r.llm_calls:.0f}", f"{r.tokens:.0f}", f"{r.cost_usd:.4f}",
             f"{r.calls_per_run:.1f}", "" if pd.isna(r.calls_per_episode) else f"{r.calls_per_episode:.1f}"]
            for r in g.itertuples()]
    return Table(name="llm_usage", caption="LLM usage (all runs; sums, and means per run or episode).",
                 header=["Method", "Model", "Agent", "Task", "Runs", "Calls", "Tokens", "Cost (USD)", "Calls/run",
                         "Calls/episode"],
                 rows=rows, data=g, align="llll" + "r" * 6,
                 notes=["iterative: agent sessions of every generation (repairs included); "
                        "online: the calls made during the Test episodes."])
