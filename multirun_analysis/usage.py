"""LLM usage per table, method, model, agent and task: calls, tokens and cost, per run and in sum
(written only when any run used an LLM); names the model the provider served where it differs.

Rows of ``method=iterative`` carry their generation's agent-session totals on each Train and
Validation row (results.parquet), so a run's usage is the sum over generations of one such row;
``method=online`` rows carry each episode's own usage, so a run's usage is their sum.
"""
from __future__ import annotations

import json
from pathlib import Path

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


#: the groups of the usage table: the table (experiment), method, model (and agent) and task
GROUP = ["experiment", "method", "model_label", "model", "agent", "task"]
#: the per-model totals (llm_usage_models.csv and the table's "all tasks" rows)
TOTAL = ["experiment", "method", "model_label", "model", "agent"]


def served_models(run_dir: str) -> set[str]:
    """The model names the provider said answered a run's calls (calls.jsonl ``response_model``)."""
    found: set[str] = set()
    try:
        with open(Path(run_dir) / "llm" / "calls.jsonl", encoding="utf-8") as f:
            for line in f:
                if '"response_model"' in line:
                    found.add(str(json.loads(line)["response_model"]))
    except (OSError, ValueError, KeyError):
        pass
    return found


def resolved_differently(model_id: str, served: set[str]) -> list[str]:
    """The served names that are not the requested model (litellm's provider prefix aside)."""
    asked = {str(model_id), str(model_id).split("/", 1)[-1]}
    return sorted(served - asked)


def _sums(runs: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    g = runs.groupby(keys, as_index=False, dropna=False).agg(
        runs=("run_dir", "size"), episodes=("episodes", "sum"), **{c: (c, "sum") for c in USAGE},
        served_as=("served_as", lambda v: ", ".join(sorted({m for ms in v for m in ms}))))
    g["tokens"] = g["prompt_tokens"] + g["completion_tokens"]
    g["calls_per_run"] = g["llm_calls"] / g["runs"]
    g["tokens_per_run"] = g["tokens"] / g["runs"]
    g["cost_usd_per_run"] = g["cost_usd"] / g["runs"]
    g["calls_per_episode"] = g["llm_calls"].where(g["episodes"] > 0) / g["episodes"].where(g["episodes"] > 0)
    return g


def _row(r, task: str) -> list[str]:
    return [r.experiment, r.method, r.model_label + (f" (served as {r.served_as})" if r.served_as else ""), task,
            str(r.runs), f"{r.llm_calls:.0f}", f"{r.tokens:.0f}", f"{r.cost_usd:.4f}", f"{r.tokens_per_run:.0f}",
            f"{r.cost_usd_per_run:.4f}", f"{r.calls_per_run:.1f}",
            "" if pd.isna(r.calls_per_episode) else f"{r.calls_per_episode:.1f}"]


def usage_table(df: pd.DataFrame) -> Table | None:
    """Calls, tokens and USD per table, method, model (and agent) and task, with each model's total
    over the tasks of a table (an "all tasks" row where it ran several; ``llm_usage_models.csv``)
    and each run's (``llm_usage_runs.csv``)."""
    runs = per_run_usage(df)
    if runs.empty or not (runs["llm_calls"] > 0).any():
        return None
    meta = df.groupby("run_dir", as_index=False).agg(experiment=("experiment", "first"),
                                                     model_id=("model_id", "first"), model_label=("model_label", "first"))
    runs = runs.merge(meta, on="run_dir", how="left")
    runs["served_as"] = [resolved_differently(m, served_models(d)) for m, d in zip(runs["model_id"], runs["run_dir"])]
    g, totals = _sums(runs, GROUP), _sums(runs, TOTAL)
    rows, rules = [], set()
    for key, part in g.groupby(TOTAL, sort=True, dropna=False):
        if rows:
            rules.add(len(rows))
        rows += [_row(r, r.task) for r in part.itertuples()]
        if len(part) > 1:
            rows += [_row(r, "all tasks") for r in totals.set_index(TOTAL).loc[[key]].reset_index().itertuples()]
    notes = ["iterative: agent sessions of every generation (repairs included); "
             "online: the calls made during the Test episodes."]
    if any(runs["served_as"].map(bool)):
        notes.append("served as: the model name the provider returned (calls.jsonl response_model) where it "
                     "differs from the requested one.")
    return Table(name="llm_usage", caption="LLM usage per table, model and task (sums; means per run or episode).",
                 header=["Table", "Method", "Model", "Task", "Runs", "Calls", "Tokens", "Cost (USD)", "Tokens/run",
                         "USD/run", "Calls/run", "Calls/episode"],
                 rows=rows, data=g, align="llll" + "r" * 8, rules_before=rules, notes=notes,
                 extra_csv={"llm_usage_models": totals, "llm_usage_runs": runs.drop(columns=["served_as"]).assign(
                     served_as=runs["served_as"].map(", ".join))})
