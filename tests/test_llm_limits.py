"""The LLM client's errors, retries and limits (calls, cost, wall clock), through the real
litellm against the scripted local server (tests/llm_server.py)."""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from llm_server import KEY_ENV, SECRET, error, hang, reply, tool_call  # noqa: E402

from clo.agents.tools.agent import ToolLoopAgent  # noqa: E402
from clo.config import ModelConfig  # noqa: E402
from clo.llm import LLMClient, SessionStopped, check_credentials  # noqa: E402

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")  # as clo.llm.backend does: never fetch it
pytest.importorskip("litellm")
from llm_helpers import budget, calls_file, make_ws, model_cfg, records  # noqa: E402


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
