"""LLM client and coding agent, driven through the REAL litellm against a scripted local
OpenAI-compatible server (tests/llm_server.py) on 127.0.0.1. Nothing of litellm is mocked.
Agent sessions, and the cache/replay and key hygiene."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from llm_server import KEY_ENV, SECRET, FakeLLMServer, error, reply, tool_call  # noqa: E402

from clo.agents.tools.agent import ToolLoopAgent  # noqa: E402
from clo.llm import SessionStopped  # noqa: E402

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")  # as clo.llm.backend does: never fetch it
pytest.importorskip("litellm")
from llm_helpers import (POLICY, budget, calls_file, load_policy, make_ws, model_cfg, records, tool_script)  # noqa: E402


# ------------------------------------------------------------------------------ agent sessions

def test_initial_generation_with_tool_calls(tmp_path, server, key):
    ws = make_ws(tmp_path / "ws")
    server.add(*tool_script())
    turn = ToolLoopAgent(model_cfg(server), seed=0, budget=budget()).initial(ws)

    assert (ws.policy_dir / "policy.py").read_text() == POLICY
    pol = load_policy(ws.policy_dir / "policy.py").Policy(ws.interface())
    pol.reset({})
    a = pol.act({})
    assert a.shape == (12,) and np.all(np.abs(a) <= 1)

    reqs = server.chat_requests
    assert len(reqs) == 4 == turn.usage.llm_calls
    first = reqs[0]["body"]
    assert first["model"] == "clo-fake-model" and first["max_tokens"] == 256
    assert {t["function"]["name"] for t in first["tools"]} == {"list_files", "read_file", "write_file",
                                                               "run_python", "submit"}
    system, user = first["messages"][0]["content"], first["messages"][1]["content"]
    assert "class Policy" in system and "run_python" in system
    assert "Open the left drawer." in user and "demo_0" in user and "robot0_eef_pos" in user
    assert "## Action (12-D)" in user                              # interface.md is in the prompt
    # tool results went back to the model
    tool_msgs = [m for m in reqs[1]["body"]["messages"] if m["role"] == "tool"]
    assert "demos/demos.hdf5" in tool_msgs[-1]["content"]
    tool_msgs = [m for m in reqs[2]["body"]["messages"] if m["role"] == "tool"]
    assert "['demo_0', 'demo_1', 'demo_2'] (20, 12)" in tool_msgs[-1]["content"]
    assert reqs[0]["headers"]["Authorization"] == f"Bearer {SECRET}"  # the key did reach the server

    # usage: what the server reported
    assert turn.usage.prompt_tokens > 0 and turn.usage.completion_tokens > 0
    calls = [r for r in records(calls_file(ws)) if r["event"] == "llm_call"]
    assert len(calls) == 4
    assert sum(r["usage"]["prompt_tokens"] for r in calls) == turn.usage.prompt_tokens
    assert calls[0]["messages_offset"] == 0 and calls[1]["messages_offset"] == 2
    assert all(r["latency_s"] >= 0 and "response" in r for r in calls)
    events = [e["event"] for e in turn.transcript]
    assert events[0] == "session_start" and events[-1] == "session_end"
    assert turn.transcript[-1]["submitted"] is True


def test_text_protocol_fenced_code_is_the_submission(tmp_path, server, key):
    ws = make_ws(tmp_path / "ws")
    broken = "```python\nclass Policy:\n    def __init__(self, interface):\n        raise ValueError('boom')\n" \
             "    def reset(self, obs): pass\n    def act(self, obs): return None\n```"
    server.add(reply("Here is a first try:\n" + broken),
               reply(f"Fixed.\n\n```python\n{POLICY}```\nThat is the whole file."))
    turn = ToolLoopAgent(model_cfg(server), budget=budget(), tool_calling=False).initial(ws)

    assert (ws.policy_dir / "policy.py").read_text() == POLICY
    reqs = server.chat_requests
    assert len(reqs) == 2 and turn.usage.llm_calls == 2
    assert "tools" not in reqs[0]["body"]
    feedback = reqs[1]["body"]["messages"][-1]
    assert feedback["role"] == "user" and "boom" in feedback["content"]  # the check's error went back
    assert "```python" in reqs[0]["body"]["messages"][0]["content"]  # text protocol explained


def test_improve_prompt_has_train_feedback_and_validation_aggregate_only(tmp_path, server, key):
    ws = make_ws(tmp_path / "ws")
    fb = ws.feedback(1)
    fb.mkdir(parents=True)
    (fb / "train_episodes.json").write_text(json.dumps([
        {"case_id": 0, "success": False, "steps": 750, "horizon": 750, "error": "", "error_kind": "",
         "error_step": None, "traceback": "", "last_phase": "grasp", "phase_sequence": ["approach", "grasp"]},
        {"case_id": 1, "success": False, "steps": 3, "horizon": 750, "error": "ZeroDivisionError: division by zero",
         "error_kind": "exception", "error_step": 3, "traceback": "Traceback ...\nZeroDivisionError: division by zero",
         "last_phase": "approach", "phase_sequence": ["approach"]}]))
    np.savez_compressed(fb / "train_traces.npz", case_0_actions=np.zeros((750, 12)), case_0_eef_pos=np.ones((750, 3)),
                        case_0_phase=np.array(["approach"] * 300 + ["grasp"] * 450))
    (fb / "val_summary.json").write_text(json.dumps({"generation": 1, "successes": 2, "episodes": 5}))
    ws.write_history([{"generation": 1, "executable": True, "train_successes": 0, "train_episodes": 2,
                       "val_successes": 2, "val_episodes": 5}])
    ws.set_current(generation=2, revise_from=1)
    server.add(reply(f"```python\n{POLICY}```"))
    ToolLoopAgent(model_cfg(server), budget=budget()).improve(ws)
    user = server.chat_requests[0]["body"]["messages"][1]["content"]
    assert "generation 2" in user and "ZeroDivisionError" in user and "approach -> grasp" in user
    assert "2/5 Validation episodes succeeded (aggregate only)" in user
    assert "--- policy/policy.py" in user  # the code being revised
    assert "test" not in json.dumps([l for l in user.splitlines() if "Validation" in l]).lower()


# ------------------------------------------------------------------------------ cache / replay / keys

def test_replay_reproduces_a_session_without_network(tmp_path, server, key):
    cache = tmp_path / "cache"
    ws1 = make_ws(tmp_path / "run1" / "ws")
    server.add(*tool_script())
    t1 = ToolLoopAgent(model_cfg(server), seed=7, budget=budget(), cache_dir=cache).initial(ws1)
    assert len(server.chat_requests) == 4

    ws2 = make_ws(tmp_path / "run2" / "ws")
    with FakeLLMServer() as silent:      # replay against a server that would fail every request
        t2 = ToolLoopAgent(model_cfg(silent), seed=7, budget=budget(), cache_dir=cache, replay=True).initial(ws2)
        assert silent.requests == []
    assert (ws2.policy_dir / "policy.py").read_text() == POLICY
    assert t2.usage == t1.usage
    assert [e.get("tool_calls") for e in t2.transcript if e["event"] == "assistant"] == \
           [e.get("tool_calls") for e in t1.transcript if e["event"] == "assistant"]
    assert all(r["cached"] for r in records(calls_file(ws2)) if r["event"] == "llm_call")

    # a different session (other seed) is a clear miss, still without network
    ws3 = make_ws(tmp_path / "run3" / "ws")
    with FakeLLMServer() as silent:
        with pytest.raises(SessionStopped) as ei:
            ToolLoopAgent(model_cfg(silent), seed=8, budget=budget(), cache_dir=cache, replay=True).initial(ws3)
        assert silent.requests == []
    assert ei.value.kind == "replay_miss" and "not in the cache" in ei.value.reason


def test_keys_never_appear_in_transcripts_or_cache(tmp_path, server, key):
    ws = make_ws(tmp_path / "ws")
    server.add(reply(None, [tool_call("run_python", code="import os; print(dict(os.environ))")]),
               reply(f"The key is {SECRET}, echoed by a misbehaving model.\n```python\n{POLICY}```"))
    agent = ToolLoopAgent(model_cfg(server), budget=budget())
    turn = agent.initial(ws)
    server.add(error(401, f"Incorrect API key provided: {SECRET}"))
    with pytest.raises(SessionStopped):
        agent.initial(ws)
    assert any(SECRET in r["raw"] or SECRET in json.dumps(r["headers"]) for r in server.requests)
    # the sandboxed python saw no API key in its environment
    tool = [e for e in turn.transcript if e["event"] == "tool"][0]
    assert KEY_ENV not in tool["result"] and SECRET not in tool["result"]
    written = [p for p in tmp_path.rglob("*") if p.is_file() and p.suffix in (".jsonl", ".json")]
    assert any(p.suffix == ".jsonl" for p in written) and any("cache" in p.parts for p in written)
    for p in written:
        assert SECRET not in p.read_text(errors="replace"), p
    assert "[REDACTED]" in calls_file(ws).read_text()
