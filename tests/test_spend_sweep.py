"""Whole sweeps with an LLM (the local OpenAI-compatible server, prices set) under agent=tools and
agent=mini_swe_agent, beside synth runs: each writer (model and agent) runs in its own job folders,
none touches another's runs, and one analysis gives a row for each; the plan is printed first (``dry_run=true``: only the plan);
``budget.sweep_cost_usd`` stops the sweep's later jobs, which end ``sweep_budget_exhausted`` and are
listed by the analysis. ``clo -m`` runs as a subprocess, as a user runs it; nothing is mocked."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from llm_helpers import POLICY
from llm_server import FakeLLMServer, reply, tool_call
from multirun_analysis import analyze

pytestmark = pytest.mark.slow

SMALL = ["task=open_drawer", "split.train=1", "split.val=1", "split.test=2", "budget.generations=1",
         "budget.error_repairs=0", "budget.max_attempts_per_generation=2", "task.horizon=60",
         "runtime.progress=false"]
SERVED = "clo-fake-model-2026-12-01"   # the snapshot the server says answered
WRITER = "openai-clo-fake-model_tools"


WRITE_POLICY = f"cat > policy/policy.py <<'EOF'\n{POLICY}EOF\necho written"


def llm(server: FakeLLMServer, *agent: str) -> list[str]:
    """The server's model with prices set, under ``agent`` (default: clo's tools, text protocol)."""
    return ["model=openai_compatible", f"model.api_base={server.base_url}", "model.model=openai/clo-fake-model",
            "model.client.max_retries=0", "model.params.max_tokens=256", "model.client.input_cost_per_token=1e-6",
            "model.client.output_cost_per_token=2e-6", *(agent or ("agent.tool_calling=false", "agent.max_turns=2"))]


def bash_session(body: dict) -> dict:
    """mini-swe-agent's turns: write the policy with a heredoc, then submit."""
    written = any(m["role"] == "tool" and "written" in str(m.get("content")) for m in body["messages"])
    command = "echo COMPLETE_TASK_AND_SUBMIT_FINAL_OUTPUT" if written else WRITE_POLICY
    return reply("THOUGHT: next step.", [tool_call("bash", command=command)])


def clo(root: Path, sweep: Path, *overrides: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "clo", "-m", f"hydra.sweep.dir={sweep}", f"archive_root={root / 'archives'}",
           *SMALL, *overrides]
    done = subprocess.run(cmd, cwd=root, env=dict(os.environ, PYTHONUNBUFFERED="1"), capture_output=True,
                          text=True, timeout=1800)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done


def snapshot(run: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in (run / "run.json", run / "results.parquet")}


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    root = tmp_path_factory.mktemp("spend")
    shared, capped = root / "preset", root / "capped"
    out: dict = {"root": root, "shared": shared, "capped": capped}
    out["synth"] = clo(root, shared)
    synth_run = shared / "0_synth_OpenDrawer_full_none_r0"
    before = snapshot(synth_run)
    with FakeLLMServer([lambda body: reply(f"```python\n{POLICY}```")] * 40, served_model=SERVED) as server:
        out["llm"] = clo(root, shared, *llm(server))
        out["requests"] = len(server.chat_requests)
        out["dry"] = clo(root, root / "dry", *llm(server), "replicate=0,1,2", "dry_run=true")
        out["dry_requests"] = len(server.chat_requests) - out["requests"]
        out["capped_run"] = clo(root, capped, *llm(server), "replicate=0,1", "budget.sweep_cost_usd=0.000001")
    with FakeLLMServer([bash_session] * 40, served_model=SERVED) as server:
        out["mini"] = clo(root, shared, *llm(server, "agent=mini_swe_agent"))
    out["synth_again"] = clo(root, shared)
    out["synth_untouched"] = snapshot(synth_run) == before
    return out


def test_a_model_given_on_the_command_line_runs_in_its_own_folders(sweeps):
    shared = sweeps["shared"]
    runs = sorted(p.parent.name for p in shared.glob("*/run.json"))
    assert runs == ["0_openai-clo-fake-model_mini_swe_agent_OpenDrawer_full_none_r0",
                    "0_openai-clo-fake-model_tools_OpenDrawer_full_none_r0", "0_synth_OpenDrawer_full_none_r0"]
    assert sweeps["synth_untouched"]  # neither LLM sweep nor the synth rerun touched the synth run
    assert "already done, skipped" in sweeps["synth_again"].stdout + sweeps["synth_again"].stderr
    for name in runs:
        assert json.loads((shared / name / "run.json").read_text())["status"] == "done"
    calls = [json.loads(line) for line in (shared / runs[1] / "llm" / "calls.jsonl").read_text().splitlines()]
    answered = [c for c in calls if c.get("event") == "llm_call" and "response" in c]
    assert answered and {c["response_model"] for c in answered} == {SERVED}

    out = sweeps["root"] / "analysis"
    analyze([shared], out, warn=None, reported=False)
    labels = [r.split("|")[1].strip() for r in (out / "table1_source.md").read_text().splitlines()
              if r.startswith("| Iterative")]
    assert sorted(labels) == ["Iterative (openai/clo-fake-model; mini-swe-agent)",
                              "Iterative (openai/clo-fake-model; tools)", "Iterative (synth)"]
    usage = (out / "llm_usage.md").read_text()
    assert f"| default | iterative | openai/clo-fake-model; tools (served as {SERVED}) | OpenDrawer | 1 |" in usage
    per_run = pd.read_csv(out / "llm_usage_runs.csv").set_index("agent")
    for agent in ("tools", "mini_swe_agent"):
        assert per_run.loc[agent, "cost_usd"] > 0 and per_run.loc[agent, "prompt_tokens"] > 0
    assert per_run.loc["synth", "llm_calls"] == 0
    per_model = pd.read_csv(out / "llm_usage_models.csv").set_index("agent")
    assert per_model.loc["tools", "cost_usd"] == pytest.approx(per_run.loc["tools", "cost_usd"])


def test_the_plan_comes_first_and_dry_run_only_prints_it(sweeps):
    # 1 generation x (2 attempts + 0 repairs) = 2 sessions of at most budget.api_calls=20 calls each
    assert f"  {WRITER}: 1 run(s), 2 session(s), <= 40 call(s), <= $" in sweeps["llm"].stdout
    assert "  synth: 1 run(s), no LLM request" in sweeps["synth"].stdout
    dry = sweeps["dry"].stdout
    assert "plan: 3 job(s), 3 run(s) (archive builds included), at most 6 agent session(s), 120 API call(s)" in dry
    assert "dry_run=true: nothing was run" in dry
    assert sweeps["dry_requests"] == 0 and not (sweeps["root"] / "dry").exists()


def test_the_sweep_cap_stops_later_jobs_and_the_analysis_lists_them(sweeps):
    capped = sweeps["capped"]
    assert "budget.sweep_cost_usd stops new sessions at $0.00" in sweeps["capped_run"].stdout
    first, second = (json.loads((capped / f"{n}_{WRITER}_OpenDrawer_full_none_r{n}" / "run.json").read_text())
                     for n in (0, 1))
    assert first["status"] == "done"  # its session started under the cap; it spent past it
    assert second["status"] == "stopped" and second["outcome"] == "sweep_budget_exhausted"
    assert "budget.sweep_cost_usd" in second["outcome_reason"]
    ledger = [json.loads(line) for line in (capped / "llm_spend.jsonl").read_text().splitlines()]
    assert ledger and all("_r0/llm/calls.jsonl" in e["calls"] for e in ledger)  # only job 0 sent requests

    out = sweeps["root"] / "capped_analysis"
    analyze([capped], out, warn=None, reported=False)
    listed = pd.read_csv(out / "runs_not_counted.csv")
    assert len(listed) == 1 and listed["status"].iloc[0] == "stopped"
    assert "sweep_cost_usd" in (out / "runs_not_counted.md").read_text()


def test_a_run_in_a_folder_named_before_the_writer_gets_a_notice(tmp_path):
    """Job folders used to be ``<n>_<Task>_<obs>_<ref>_r<r>``: such a run of the same job is not
    resumed by its new name, so the plan says where it is and how to move it."""
    sweep = tmp_path / "sweep"
    old = sweep / "0_OpenDrawer_full_none_r0"
    old.mkdir(parents=True)
    (old / "run.json").write_text(json.dumps({"model": "synth", "agent": "synth", "task": "OpenDrawer", "obs": "full",
                                              "ref": "none", "replicate": 0, "status": "done"}))
    new = sweep / "0_synth_OpenDrawer_full_none_r0"
    done = clo(tmp_path, sweep, "dry_run=true")
    assert (f"notice: {old} was named before job folders named the model and agent; this job now runs in {new}. "
            f"To resume it there rather than start over: mv {old} {new}") in done.stdout
    other = clo(tmp_path, sweep, "dry_run=true", "model=openai_compatible")  # not that run's model: no notice
    assert "notice:" not in other.stdout


def test_a_spent_sweep_starts_no_archive_build_and_records_each_job(tmp_path):
    """A transfer job whose archive is missing would first run the source tasks: once the sweep has
    spent its cap, neither they nor the job start, and the job says why in its run.json."""
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "llm_spend.jsonl").write_text(json.dumps({"cost_usd": 1.0}) + "\n")  # spent by earlier jobs
    done = clo(tmp_path, sweep, "task=close_drawer", "ref=best4", "model=openai_compatible",
               "model.api_base=http://127.0.0.1:9/v1", "budget.sweep_cost_usd=0.5")
    assert "archive building stopped" in done.stderr + done.stdout
    job = sweep / "0_openai-Qwen-Qwen2.5-Coder-32B-Instruct_tools_CloseDrawer_full_best4_r0"  # the preset's model
    info = json.loads((job / "run.json").read_text())
    assert info["status"] == "stopped" and info["outcome"] == "sweep_budget_exhausted"
    builds = list((tmp_path / "archives").rglob("run.json"))
    assert builds and all(json.loads(b.read_text())["status"] == "stopped" for b in builds)
