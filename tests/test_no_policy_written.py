"""An agent session that writes nothing leaves clo's scaffold in workspace/policy/: that is no policy.
The generation is not executable, never selected and never exported; the run ends
``no_executable_policy`` (0/N). One session of each agent scaffold against the local
OpenAI-compatible server (tests/llm_server.py), through the real litellm."""
from __future__ import annotations

import json
import os

import pandas as pd
import pytest

from clo.job.runner import run_job
from clo.method.iterative import NO_POLICY_WRITTEN, no_policy_written
from clo.protocols import SCAFFOLD
from llm_server import KEY_ENV, SECRET, FakeLLMServer, reply, tool_call

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
pytest.importorskip("litellm")

SMALL = ["task=open_drawer", "method=iterative", "model=openai_compatible", "model.model=openai/clo-fake-model",
         f"model.api_key_env={KEY_ENV}", "model.client.max_retries=0", "model.params.max_tokens=256",
         "split.train=1", "split.val=1", "split.test=2", "budget.generations=1", "budget.error_repairs=0",
         "budget.max_attempts_per_generation=2", "task.horizon=40", "runtime.progress=false"]
AGENTS = {
    # the text protocol: every answer is a sentence, never a code block
    "tools": (["agent=tools", "agent.tool_calling=false", "agent.max_turns=2"],
              lambda body: reply("I would open the drawer by pulling its handle.")),
    # bash commands that look around and write nothing, until the step limit
    "mini_swe_agent": (["agent=mini_swe_agent", "agent.max_steps=2"],
                       lambda body: reply("THOUGHT: look.", [tool_call("bash", command="pwd; echo $HOME; ls policy")])),
}


@pytest.mark.parametrize("agent", sorted(AGENTS))
def test_a_session_that_writes_nothing_has_no_policy(agent, compose, tmp_path, monkeypatch):
    if agent == "mini_swe_agent":
        pytest.importorskip("minisweagent")
    overrides, answer = AGENTS[agent]
    monkeypatch.setenv(KEY_ENV, SECRET)
    with FakeLLMServer([answer] * 20) as server:
        cfg = compose([*SMALL, *overrides, f"model.api_base={server.base_url}",
                       f"archive_root={tmp_path / 'archives'}"])
        summary = run_job(cfg, tmp_path / "run", tmp_path)
        requests = list(server.chat_requests)
    run = tmp_path / "run"
    assert len(requests) == 4                     # two sessions (initial, then the retry), two calls each
    for r in requests:                            # prompts and command output name no host directory
        assert str(tmp_path) not in r["raw"] and os.path.realpath(tmp_path) not in r["raw"]
    if agent == "mini_swe_agent":
        seen = [m["content"] for m in requests[1]["body"]["messages"] if m["role"] == "tool"][-1]
        out = json.loads(seen[0]["text"] if isinstance(seen, list) else seen)["output"]
        assert out == ".\n~\npolicy.py\n"              # pwd, $HOME: the workspace and the session's home
    assert summary["outcome"] == "no_executable_policy"
    info = json.loads((run / "run.json").read_text())
    assert info["outcome"] == "no_executable_policy"
    assert info["selected_generation"] is None and info["first_executable_generation"] is None
    assert (info["test_successes"], info["test_episodes"]) == (0, 2)
    assert summary["archive_exports"] == {} and not (tmp_path / "archives").exists()
    assert (run / "generations" / "g01" / "policy" / "policy.py").read_text() == SCAFFOLD

    df = pd.read_parquet(run / "results.parquet")
    train = df[df.split == "train"]
    assert not train.executable.any() and set(train.error_kind) == {NO_POLICY_WRITTEN}
    assert not df.selected.any() and not df.first_executable.any()
    assert set(df[df.split == "test"].error_kind) == {"no_executable_policy"}
    assert not (run / "selected" / "policy").exists()
    # the retry session was told why
    episodes = json.loads((run / "workspace" / "feedback" / "g01" / "train_episodes.json").read_text())
    assert "still clo's scaffold" in episodes[0]["error"]


def test_only_the_unchanged_scaffold_counts_as_no_policy(tmp_path):
    (tmp_path / "policy.py").write_text(SCAFFOLD)
    assert no_policy_written(tmp_path)
    (tmp_path / "policy.py").write_text(SCAFFOLD.replace("action[6] = -1.0", "action[6] = 1.0"))
    assert not no_policy_written(tmp_path)
    (tmp_path / "policy.py").unlink()
    assert not no_policy_written(tmp_path)            # a missing file is not executable for its own reason
