"""A run whose coding agent never writes executable code is a result (0/N on Test), not a failed
run that the tables leave out; infrastructure failures stay failed and are listed as not counted.

The agent is the real litellm client against a local OpenAI-compatible server (tests/llm_server.py)
that answers every request with a policy whose act() raises. Nothing of litellm is mocked."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pandas as pd
import pytest

from clo.job.runner import run_job
from clo.sim.cases import family_seed_base, make_cases
from llm_server import KEY_ENV, SECRET, FakeLLMServer, reply
from multirun_analysis import analyze

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")  # as clo.llm.client does: never fetch it
pytest.importorskip("litellm")

RAISING_POLICY = '''import numpy as np


class Policy:
    def __init__(self, interface):
        self.dim = int(interface.get("action_dim", 12))

    def reset(self, obs):
        pass

    def act(self, obs):
        raise RuntimeError("this model cannot write a working policy")
'''
HORIZON = 60
SMALL = ["split.train=1", "split.val=1", "split.test=2", "budget.generations=1", "budget.error_repairs=0",
         "budget.max_attempts_per_generation=2", f"task.horizon={HORIZON}", "runtime.progress=false"]


def nocode_overrides(server, root) -> list[str]:
    return ["task=open_drawer", "method=iterative", "model=openai_compatible", f"model.api_base={server.base_url}",
            "model.model=openai/clo-fake-model", f"model.api_key_env={KEY_ENV}", "model.client.max_retries=0",
            "model.params.max_tokens=256", "agent.tool_calling=false", "agent.max_turns=2",
            f"archive_root={root / 'archives'}", *SMALL]


def rows_md(path) -> dict[str, list[str]]:
    out = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("|") and not line.startswith(("|:", "|-")):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            out[cells[0]] = cells[1:]
    return out


@pytest.fixture(scope="module")
def nocode_run(compose, tmp_path_factory):
    root = tmp_path_factory.mktemp("nocode")
    with pytest.MonkeyPatch.context() as mp, FakeLLMServer() as server:
        mp.setenv(KEY_ENV, SECRET)
        server.add(*[lambda body: reply(f"Here is the policy.\n```python\n{RAISING_POLICY}```")] * 20)
        cfg = compose(nocode_overrides(server, root))
        summary = run_job(cfg, root / "sweep" / "0_nocode", root)
        calls = len(server.chat_requests)
    return root / "sweep" / "0_nocode", summary, cfg, calls


def test_a_run_without_executable_code_is_a_result(nocode_run):
    run, summary, cfg, calls = nocode_run
    assert calls == 2                                     # the initial session and one repair
    info = json.loads((run / "run.json").read_text())
    assert info["status"] == "done" and info["outcome"] == "no_executable_policy" == summary["outcome"]
    assert info["selected_generation"] is None and info["first_executable_generation"] is None
    assert (info["test_successes"], info["test_episodes"]) == (0, 2)
    assert "no generation produced an executable policy" in info["outcome_reason"]

    df = pd.read_parquet(run / "results.parquet")
    train = df[df.split == "train"]
    assert len(train) == 1 and not train.executable.any()
    assert "this model cannot write a working policy" in train.error.iloc[0]
    test = df[df.split == "test"]
    cases = make_cases("OpenDrawer", "test", 2, seed_base=family_seed_base(cfg.split.family, cfg.replicate))
    assert test.case_id.tolist() == [c.case_id for c in cases] and test.seed.tolist() == [c.seed for c in cases]
    assert not test.success.any() and not test.selected.any() and not test.first_executable.any()
    assert set(test.error_kind) == {"no_executable_policy"}
    assert test.error.str.startswith("[no_executable_policy] no generation produced an executable policy").all()
    assert not (run / "selected" / "policy").exists()
    assert json.loads((run / "selected" / "selection.json").read_text())["outcome"] == "no_executable_policy"

    out = run.parent / "analysis"
    analyze([run.parent], out, warn=None)
    t1 = rows_md(out / "table1_source.md")
    assert t1["Iterative (openai_compatible; tools)"] == ["0.0 (0/2) [0, 66]", "0.0 [0, 66]"]
    assert t1["First executable (openai_compatible; tools)"] == ["0.0 (0/2) [0, 66]", "0.0 [0, 66]"]
    assert rows_md(out / "runs_not_counted.md")["none"][0] == ""
    runs = pd.read_csv(out / "runs.csv")
    assert runs.outcome.tolist() == ["no_executable_policy"] and runs.test_n.tolist() == [2]
    usage = pd.read_csv(out / "llm_usage.csv")
    assert usage.llm_calls.tolist() == [2]


def test_rerunning_a_no_code_run_skips_it(nocode_run, compose, monkeypatch):
    run, _, cfg, _ = nocode_run
    monkeypatch.setenv(KEY_ENV, SECRET)
    again = run_job(cfg, run, run.parent.parent)           # done: nothing simulated, no request made
    assert again["outcome"] == "no_executable_policy" and again["test_episodes"] == 2


@pytest.mark.slow
def test_a_mixed_sweep_counts_the_no_code_run_and_lists_the_failed_ones(nocode_run, compose, tmp_path,
                                                                         monkeypatch, capsys):
    """A no-code run next to a normal synth run, a run of the same LLM that did write working code,
    a run the simulator crashed in and a killed run: the no-code run is 0/2 in Table I and pools
    with the other run of its model (k/4, not k/2); the failed and the interrupted run are only in
    the runs-not-counted table."""
    import clo.method.iterative

    sweep = tmp_path / "sweep"
    shutil.copytree(nocode_run[0], sweep / "0_nocode")
    longer = [o for o in SMALL if not o.startswith("task.horizon=")] + ["task.horizon=300"]  # can succeed
    synth = run_job(compose(longer + [f"archive_root={tmp_path / 'a'}", "export_archive=false"]),
                    sweep / "1_synth", tmp_path)
    assert synth["outcome"] == "policy_selected"
    k = synth["test_successes"]

    # the same LLM in another replicate, where it did write working code that solved both Test cases
    # (the synth run's episodes, relabelled; successes set so the pooled count does not hang on synth)
    shutil.copytree(sweep / "1_synth", sweep / "4_llm_ok")
    llm = {"model": "openai_compatible", "agent": "tools", "replicate": 1}  # the no-code run's model and agent
    df = pd.read_parquet(sweep / "4_llm_ok" / "results.parquet").assign(**llm)
    df.loc[df.split == "test", "success"] = True
    df.to_parquet(sweep / "4_llm_ok" / "results.parquet", index=False)
    info = json.loads((sweep / "4_llm_ok" / "run.json").read_text())
    info.update(llm)
    (sweep / "4_llm_ok" / "run.json").write_text(json.dumps(info))

    def crash(ctx):
        raise RuntimeError("mujoco.FatalError: simulator crashed (test)")

    monkeypatch.setattr(clo.method.iterative, "run_iterative", crash)
    with pytest.raises(RuntimeError, match="simulator crashed"):
        run_job(compose(SMALL + ["obs=no_geom", f"archive_root={tmp_path / 'a'}"]), sweep / "2_crash", tmp_path)
    assert json.loads((sweep / "2_crash" / "run.json").read_text())["status"] == "failed"

    killed = sweep / "3_killed"                           # a job SIGKILLed mid-run: status running, no process
    shutil.copytree(sweep / "1_synth", killed)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    info = json.loads((killed / "run.json").read_text())
    info.update(status="running", pid=dead.pid, replicate=1)
    (killed / "run.json").write_text(json.dumps(info))

    out = sweep / "analysis"
    analyze([sweep], out, log=print, warn=None)
    printed = capsys.readouterr().out
    t1 = rows_md(out / "table1_source.md")
    assert t1["Iterative (openai_compatible; tools)"][0].startswith("50.0 (2/4) [")
    assert t1["First executable (openai_compatible; tools)"][0].startswith("50.0 (2/4) [")
    assert t1["Iterative (synth)"][0].startswith(f"{100 * k / 2:.1f} ({k}/2) [")
    assert "no executable policy (outcome no_executable_policy); counted as 0/2" in printed
    nc = rows_md(out / "runs_not_counted.md")
    assert set(nc) == {"Run directory", str(sweep / "2_crash"), str(sweep / "3_killed")}
    assert nc[str(sweep / "2_crash")] == ["OpenDrawer", "no_geom", "none", "synth", "synth", "failed",
                                          "RuntimeError: mujoco.FatalError: simulator crashed (test)"]
    assert nc[str(sweep / "3_killed")][5] == "running"
    assert nc[str(sweep / "3_killed")][6] == f"interrupted: status running but its process {dead.pid} is gone"
    assert "Runs not counted" in printed and "simulator crashed (test)" in printed
    csv = pd.read_csv(out / "runs_not_counted.csv")
    assert sorted(csv.status) == ["failed", "running"]
    runs = pd.read_csv(out / "runs.csv").set_index("outcome")
    assert sorted(runs.index) == ["no_executable_policy", "policy_selected", "policy_selected"]
    print(printed, file=sys.stderr)  # the tables as the analysis printed them (pytest -s shows them)


def test_no_code_for_reasons_outside_the_agent_is_an_infrastructure_failure(tmp_path):
    """The policy process never started, or every agent session ended on a provider error: the run
    raises (status failed, not counted) instead of recording 0/N against the model."""
    from clo.method.iterative import Candidate, infrastructure_failure

    def generation(g, error, stopped):
        d = tmp_path / "generations" / f"g{g:02d}"
        d.mkdir(parents=True, exist_ok=True)
        (d / "train_episodes.json").write_text(json.dumps([{"steps": 0, "error": error}]))
        (d / "transcript.jsonl").write_text(json.dumps({"event": "session_end", "stopped": stopped}) + "\n")
        return Candidate(g, False, 0, 1, 0, 0, 1)

    no_start = "[crash] could not start the policy process (bwrap backend): [Errno 2] No such file"
    assert "never started" in infrastructure_failure(tmp_path, [generation(1, no_start, None)])
    down = [generation(g, "[exception] loading policy.py raised FileNotFoundError", "provider_error") for g in (1, 2)]
    assert "every agent session (2) ended on an LLM provider error" in infrastructure_failure(tmp_path, down)
    mixed = [*down, generation(3, "[exception] Policy.act() raised RuntimeError: x", None)]
    assert infrastructure_failure(tmp_path, mixed) is None       # the model did answer: its result
