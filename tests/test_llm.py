"""LLM client and coding agent, driven through the REAL litellm against a scripted local
OpenAI-compatible server (tests/llm_server.py) on 127.0.0.1. Nothing of litellm is mocked."""
from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from llm_server import KEY_ENV, SECRET, FakeLLMServer, error, hang, reply, tool_call  # noqa: E402

from clo.agents.tools.agent import ToolLoopAgent  # noqa: E402
from clo.agents.tools.workspace_tools import WorkspaceTools, extract_policy  # noqa: E402
from clo.config import BudgetConfig, ClientConfig, ModelConfig  # noqa: E402
from clo.llm import LLMClient, SessionStopped, check_credentials, provider_params  # noqa: E402
from clo.llm.options import MISPLACED  # noqa: E402
from clo.protocols import Workspace  # noqa: E402
from clo.obs.schema import interface_dict, interface_markdown  # noqa: E402

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")  # as clo.llm.backend does: never fetch it
pytest.importorskip("litellm")

MODEL = "openai/clo-fake-model"

POLICY = '''import numpy as np


class Policy:
    def __init__(self, interface):
        self.dim = int(interface.get("action_dim", 12))

    def reset(self, obs):
        self.phase = "approach"

    def act(self, obs):
        a = np.zeros(self.dim)
        a[6] = -1.0
        a[11] = -1.0
        return a
'''


# ------------------------------------------------------------------------------ helpers

def make_ws(root: Path, n_demos: int = 3) -> Workspace:
    ws = Workspace(root)
    args = ("full", "OpenDrawer", "Open the left drawer.", 750, 64, 64)
    ws.init(interface_dict(*args), interface_markdown(*args))
    ws.demos.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    with h5py.File(ws.demos, "w") as f:
        data = f.create_group("data")
        for i in range(n_demos):
            T = 20 + i
            g = data.create_group(f"demo_{i}")
            g.attrs["ep_meta"] = json.dumps({"instruction": "Open the left drawer."})
            g.attrs["num_samples"] = T
            act = np.clip(rng.normal(size=(T, 12)), -1, 1)
            act[:, 6] = np.where(np.arange(T) < T // 2, -1.0, 1.0)
            g.create_dataset("actions", data=act)
            g.create_dataset("states", data=rng.normal(size=(T, 8)))
            obs = g.create_group("obs")
            obs.create_dataset("robot0_eef_pos", data=rng.normal(size=(T, 3)))
            obs.create_dataset("robot0_base_to_eef_pos", data=rng.normal(size=(T, 3)))
            obs.create_dataset("contact_gripper", data=np.arange(T) > T - 5)
            obs.create_dataset("robot0_agentview_left_image", data=np.zeros((1, 8, 8, 3), np.uint8))
    return ws


def model_cfg(server: FakeLLMServer | None, **options) -> ModelConfig:
    """A litellm model at ``server``; ``options`` go to ``ModelConfig``, ``ClientConfig`` or params."""
    client = {"timeout_s": 10, "max_retries": 2, "retry_base_s": 0.01, "retry_max_s": 0.05}
    params, fields = {"max_tokens": 256}, {}
    for k, v in options.items():
        where = fields if k in ("replay", "cache_dir") else client if k in ClientConfig.__dataclass_fields__ else params
        where[k] = v
    return ModelConfig(name="fake", backend="litellm", model=MODEL, api_key_env=KEY_ENV,
                       api_base=server.base_url if server else "http://127.0.0.1:9/v1", params=params,
                       client=ClientConfig(**client), **fields)


def budget(**kw) -> BudgetConfig:
    b = dict(name="test", generations=1, wall_clock_s=120.0, api_calls=20, cost_usd=5.0)
    b.update(kw)
    return BudgetConfig(**b)


def calls_file(ws: Workspace) -> Path:
    return ws.root.parent / "llm" / "calls.jsonl"


def records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def tool_script() -> list:
    return [
        reply("Let me look around.", [tool_call("list_files", path=".")]),
        reply(None, [tool_call("run_python", code="import h5py\nf = h5py.File('demos/demos.hdf5')\n"
                                                   "print(sorted(f['data'].keys()), f['data/demo_0/actions'].shape)")]),
        reply(None, [tool_call("write_file", path="policy/policy.py", content=POLICY)]),
        reply(None, [tool_call("submit", notes="first version")]),
    ]


def load_policy(path: Path):
    spec = importlib.util.spec_from_file_location("written_policy", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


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


# ------------------------------------------------------------------------------ errors and retries

def test_429_then_success(tmp_path, server, key):
    server.add(error(429, "Rate limit reached", type_="rate_limit_error"), reply("hello"))
    slept = []
    c = LLMClient(model_cfg(server), budget(), tmp_path / "calls.jsonl", tmp_path / "cache", sleep=slept.append)
    out = c.complete([{"role": "user", "content": "hi"}])
    assert out.content == "hello"
    assert len(server.chat_requests) == 2 and c.usage.calls == 2 and c.usage.completions == 1
    assert slept == [pytest.approx(0.01)]
    recs = records(tmp_path / "calls.jsonl")
    assert recs[0]["error"]["kind"] == "transient" and recs[0]["error"]["status"] == 429
    assert recs[1]["response"]["content"] == "hello"


def test_500_three_times_gives_up_after_the_retries(tmp_path, server, key):
    server.add(error(500), error(500), error(500), reply("never reached"))
    c = LLMClient(model_cfg(server, max_retries=2), budget(), tmp_path / "calls.jsonl", None)
    with pytest.raises(SessionStopped) as ei:
        c.complete([{"role": "user", "content": "hi"}])
    assert ei.value.kind == "provider_error" and not ei.value.fatal
    assert "3 attempts" in ei.value.reason and "InternalServerError" in ei.value.reason
    assert len(server.chat_requests) == 3


def test_500_three_times_then_success_with_three_retries(tmp_path, server, key):
    server.add(error(500), error(502), error(503), reply("ok"))
    c = LLMClient(model_cfg(server, max_retries=3), budget(), None, None)
    assert c.complete([{"role": "user", "content": "hi"}]).content == "ok"
    assert len(server.chat_requests) == 4


def test_hanging_response_times_out_and_is_retried(tmp_path, server, key):
    server.add(hang(10), reply("after the timeout"), hang(10), hang(10))
    c = LLMClient(model_cfg(server, timeout_s=0.5, max_retries=1), budget(), tmp_path / "calls.jsonl", None)
    t0 = time.monotonic()
    assert c.complete([{"role": "user", "content": "hi"}]).content == "after the timeout"
    with pytest.raises(SessionStopped) as ei:
        c.complete([{"role": "user", "content": "again"}])
    assert time.monotonic() - t0 < 6
    assert ei.value.kind == "provider_error" and "Timeout" in ei.value.reason
    assert len(server.chat_requests) == 4


def test_backoff_doubles_is_capped_and_honours_retry_after(tmp_path, server, key):
    server.add(error(429, retry_after=0.05), error(503), error(429, retry_after=9), error(503), reply("ok"))
    slept = []
    c = LLMClient(model_cfg(server, max_retries=4, retry_base_s=0.01, retry_max_s=0.1), budget(), None, None,
                  sleep=slept.append)
    assert c.complete([{"role": "user", "content": "hi"}]).content == "ok"
    # Retry-After 0.05 > 0.01; then 0.02; Retry-After 9 capped at 0.1; 0.08
    assert slept == pytest.approx([0.05, 0.02, 0.1, 0.08])
    assert c.usage.calls == 5 == len(server.chat_requests)


def test_backoff_past_the_wall_clock_stops_the_session(tmp_path, server, key):
    server.add(error(429, retry_after=5), reply("never reached"))
    c = LLMClient(model_cfg(server, retry_max_s=60.0), budget(wall_clock_s=2.0), tmp_path / "calls.jsonl", None,
                  sleep=lambda s: pytest.fail(f"slept {s} s past the wall clock"))
    with pytest.raises(SessionStopped) as ei:
        c.complete([{"role": "user", "content": "hi"}])
    assert ei.value.kind == "wall_clock" and "backing off" in ei.value.reason
    assert len(server.chat_requests) == 1
    assert [r["event"] for r in records(tmp_path / "calls.jsonl")] == ["llm_call", "session_stopped"]


def test_wrong_key_stops_cleanly_with_a_clear_message(tmp_path, server, key):
    ws = make_ws(tmp_path / "ws")
    server.add(error(401, f"Incorrect API key provided: {SECRET}.", code="invalid_api_key",
                     type_="invalid_request_error"))
    agent = ToolLoopAgent(model_cfg(server), budget=budget())
    with pytest.raises(SessionStopped) as ei:
        agent.initial(ws)
    assert ei.value.kind == "auth" and ei.value.fatal
    assert "authentication failed" in ei.value.reason and KEY_ENV in ei.value.reason
    assert SECRET not in ei.value.reason and SECRET not in str(ei.value)
    assert len(server.chat_requests) == 1  # not retried
    assert records(calls_file(ws))[-1]["event"] == "session_end"


def test_context_window_error_ends_the_session_not_the_run(tmp_path, server, key):
    ws = make_ws(tmp_path / "ws")
    server.add(error(400, "This model's maximum context length is 8192 tokens. However, your messages "
                          "resulted in 9000 tokens.", code="context_length_exceeded", type_="invalid_request_error"))
    turn = ToolLoopAgent(model_cfg(server), budget=budget()).initial(ws)
    assert turn.transcript[-1]["stopped"] == "context_window" and turn.usage.llm_calls == 1


def test_missing_key_fails_before_anything_runs(monkeypatch):
    monkeypatch.delenv(KEY_ENV, raising=False)
    with pytest.raises(SessionStopped) as ei:
        check_credentials(model_cfg(None))
    assert KEY_ENV in str(ei.value) and ei.value.kind == "credentials" and ei.value.fatal
    check_credentials(model_cfg(None, replay=True))               # replay needs no key
    check_credentials(ModelConfig())                              # synth: nothing to check
    check_credentials(ModelConfig(name="local", backend="litellm", model="ollama_chat/x", api_key_env=None))
    monkeypatch.setenv(KEY_ENV, "x" * 10)
    check_credentials(model_cfg(None))


# ------------------------------------------------------------------------------ limits

def _endless_list_files(body):
    return reply(None, [tool_call("list_files", path="policy")])


def test_call_limit_stops_the_session_at_exactly_the_limit(tmp_path, server, key):
    ws = make_ws(tmp_path / "ws")
    server.add(*[_endless_list_files] * 50)
    turn = ToolLoopAgent(model_cfg(server), budget=budget(api_calls=3)).initial(ws)
    assert len(server.chat_requests) == 3 == turn.usage.llm_calls
    assert turn.transcript[-1]["stopped"] == "api_calls"
    stops = [r for r in records(calls_file(ws)) if r["event"] == "session_stopped"]
    assert stops and "API-call limit reached: 3 of 3" in stops[0]["reason"]


def test_call_limit_counts_retries(tmp_path, server, key):
    server.add(error(429), error(429), error(429), reply("x"))
    c = LLMClient(model_cfg(server, max_retries=5), budget(api_calls=2), None, None)
    with pytest.raises(SessionStopped) as ei:
        c.complete([{"role": "user", "content": "hi"}])
    assert ei.value.kind == "api_calls" and len(server.chat_requests) == 2


def test_cost_cap_is_never_exceeded(tmp_path, server, key):
    ws = make_ws(tmp_path / "ws")
    price = 2e-6
    cap = 0.05
    server.add(*[_endless_list_files] * 200)
    cfg = model_cfg(server, input_cost_per_token=price, output_cost_per_token=price, max_tokens=200)
    turn = ToolLoopAgent(cfg, budget=budget(cost_usd=cap, api_calls=200)).initial(ws)
    calls = [r for r in records(calls_file(ws)) if r["event"] == "llm_call"]
    assert turn.transcript[-1]["stopped"] == "cost_cap"
    assert 2 <= len(server.chat_requests) == len(calls) < 200
    # the recorded cost is the server's usage times the registered prices
    for r in calls:
        assert r["cost_usd"] == pytest.approx((r["usage"]["prompt_tokens"] + r["usage"]["completion_tokens"]) * price)
    assert turn.usage.cost_usd == pytest.approx(sum(r["cost_usd"] for r in calls))
    assert turn.usage.cost_usd <= cap
    # the pre-call bound held for every call, and the session did not stop absurdly early
    assert all(r["cost_usd"] <= r["estimate_usd"] for r in calls)
    assert turn.usage.cost_usd + 2 * max(r["estimate_usd"] for r in calls) > cap


def test_wall_clock_limit_is_checked_before_the_call(tmp_path, server, key):
    server.add(reply("x"))
    c = LLMClient(model_cfg(server), budget(wall_clock_s=0.0), None, None)
    with pytest.raises(SessionStopped) as ei:
        c.complete([{"role": "user", "content": "hi"}])
    assert ei.value.kind == "wall_clock" and len(server.chat_requests) == 0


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


# ------------------------------------------------------------------------------ tools

def test_tools_stay_inside_the_workspace(tmp_path):
    ws = make_ws(tmp_path / "ws")
    ref = tmp_path / "archive_src" / "OpenDrawer"
    ref.mkdir(parents=True)
    (ref / "policy.py").write_text("# reference\n")
    os.symlink(ref.parent, ws.archive, target_is_directory=True)
    (tmp_path / "outside.txt").write_text("secret")
    os.symlink(tmp_path / "outside.txt", ws.policy_dir / "escape.txt")
    t = WorkspaceTools(ws)
    assert "refused" in t.call("read_file", {"path": "../outside.txt"})
    assert "refused" in t.call("read_file", {"path": "/etc/passwd"})
    assert "refused" in t.call("read_file", {"path": "policy/escape.txt"})
    assert "refused" in t.call("write_file", {"path": "policy/escape.txt", "content": "x"})
    assert "refused" in t.call("write_file", {"path": "archive/OpenDrawer/policy.py", "content": "x"})
    assert "refused" in t.call("write_file", {"path": "interface.md", "content": "x"})
    assert "refused" in t.call("write_file", {"path": "policy/../../x.py", "content": "x"})
    assert (ref / "policy.py").read_text() == "# reference\n"
    assert t.call("read_file", {"path": "archive/OpenDrawer/policy.py"}) == "# reference\n"
    assert t.references == ["archive/OpenDrawer/policy.py"]
    assert "archive/OpenDrawer/policy.py" in t.call("list_files", {"path": "."})
    assert "binary" in t.call("read_file", {"path": "demos/demos.hdf5"})
    assert t.call("write_file", {"path": "policy/helpers/util.py", "content": "X = 1\n"}).startswith("wrote")
    assert "error" in t.call("nope", {}) and "JSON" in t.call("read_file", "{not json")


def test_run_python_is_sandboxed(tmp_path, monkeypatch):
    monkeypatch.setenv("CLO_TEST_SHOULD_NOT_LEAK", "leak")
    ws = make_ws(tmp_path / "ws")
    t = WorkspaceTools(ws, python_timeout_s=3)
    out = t.run_python("import os, numpy, h5py\nprint(sorted(os.environ))\n"
                       "print(h5py.File('demos/demos.hdf5')['data/demo_1/actions'].shape)")
    assert "(21, 12)" in out and "CLO_TEST_SHOULD_NOT_LEAK" not in out
    assert "not allowed" in t.run_python("import mujoco")
    assert "timed out" in t.run_python("while True: pass")
    assert "Error" in t.run_python("open('demos/x', 'w')")          # the workspace is read-only
    assert not (ws.root / "demos" / "x").exists()


def test_extract_policy_takes_the_last_block_with_class_policy():
    text = "```python\nprint(1)\n```\n```python\nclass Policy:\n    pass\n```\n```py\nclass Policy:\n    x = 2\n```"
    assert extract_policy(text) == "class Policy:\n    x = 2\n"
    assert extract_policy("no code here") is None


# ------------------------------------------------------------------------------ configs and import hygiene

@pytest.mark.parametrize("option", ["synth", "openai", "anthropic", "gemini", "ollama", "openai_compatible"])
def test_each_model_option_selects_its_agent(compose, option):
    from clo.agents import build_agent
    from clo.agents.synth.agent import SynthAgent
    from clo.config import job_config

    job = job_config(compose([f"model={option}"]))
    agent = build_agent(job.agent, model=job.model, seed=5, budget=job.budget, sandbox="none")
    assert type(agent) is (SynthAgent if option == "synth" else ToolLoopAgent) and agent.seed == 5
    if option != "synth":
        assert (agent.cfg, agent.budget, agent.sandbox) == (job.model, job.budget, "none")
        assert (agent.tool_calling, agent.max_turns, agent.python_timeout_s, agent.max_tool_output_chars) == \
            (True, 40, 60.0, 12000)


def test_agent_options_are_typed(compose):
    from clo.agents import build_agent

    cfg = compose(["model=openai_compatible", "agent.tool_calling=false", "agent.max_turns=3"])
    agent = build_agent(cfg.agent, model=cfg.model, seed=0, budget=cfg.budget, sandbox="auto")
    assert (agent.tool_calling, agent.max_turns) == (False, 3)
    with pytest.raises(Exception, match="max_turnz"):
        compose(["model=openai_compatible", "agent.max_turnz=3"])
    with pytest.raises(Exception, match="max_turns"):
        compose(["model=openai_compatible", "agent.max_turns=many"])


@pytest.mark.parametrize("overrides", [["model=synth", "agent=tools"], ["model=openai", "agent=synth"]])
def test_an_agent_that_contradicts_the_model_is_a_config_error(compose, overrides):
    from clo.config import ConfigError, job_config
    from clo.job.validate import validate

    agent = overrides[1]
    with pytest.raises(ConfigError, match=f"drop {agent}"):
        validate(job_config(compose(overrides)))


@pytest.mark.parametrize("option", ["openai", "anthropic", "gemini", "ollama", "openai_compatible"])
def test_model_configs_compose_with_the_schema(compose, option, monkeypatch):
    cfg = compose([f"model={option}"])
    assert cfg.model.backend == "litellm" and "/" in cfg.model.model
    assert not set(provider_params(cfg.model)) & set(MISPLACED) and cfg.model.client.timeout_s > 0
    if cfg.model.api_key_env:
        monkeypatch.delenv(cfg.model.api_key_env, raising=False)
        with pytest.raises(SessionStopped, match=cfg.model.api_key_env):
            check_credentials(cfg.model)
        monkeypatch.setenv(cfg.model.api_key_env, "k" * 8)
    check_credentials(cfg.model)
    assert compose([f"model={option}", "model.replay=true"]).model.replay is True


@pytest.mark.parametrize("param, home", [("timeout_s", "model.client.timeout_s"), ("replay", "model.replay"),
                                         ("tool_calling", "agent.tool_calling")])
def test_a_client_or_agent_option_in_params_fails_at_start(param, home, monkeypatch):
    monkeypatch.setenv(KEY_ENV, SECRET)
    cfg = model_cfg(None)
    cfg.params[param] = 1
    with pytest.raises(SessionStopped, match=home) as ei:
        check_credentials(cfg)
    assert ei.value.fatal
    with pytest.raises(SessionStopped, match=home):
        LLMClient(cfg, budget())


def test_a_misspelt_client_option_fails_at_compose(compose):
    from hydra.errors import ConfigCompositionException
    assert compose(["model=openai", "model.client.timeout_s=5"]).model.client.timeout_s == 5
    with pytest.raises(ConfigCompositionException, match="timout_s"):
        compose(["model=openai", "model.client.timout_s=5"])


def test_cli_does_not_import_litellm():
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    code = ("import sys, clo.cli, clo.llm, clo.agents.tools; from clo.agents import build_agent; "
            "print('litellm' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "clo", "--help"], capture_output=True,
                       text=True, env=env, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "model" in r.stdout
    imported = [line.rsplit("|", 1)[-1].strip() for line in r.stderr.splitlines() if line.startswith("import time:")]
    assert "hydra" in imported and not any(m.split(".")[0] == "litellm" for m in imported)
