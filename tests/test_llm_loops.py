"""Loops noticed: a scripted model (tests/llm_server.py) that repeats the same failing action. The
third identical failure is explained to the model, a fourth ends the session early, and both are
transcript records, for agent=tools (tool calls and the text protocol) and agent=mini_swe_agent."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from llm_helpers import POLICY, budget, calls_file, make_ws, model_cfg, records  # noqa: E402
from llm_server import reply, tool_call  # noqa: E402

from clo.agents.tools.agent import ToolLoopAgent  # noqa: E402

REPEATS = 6  # scripted; the session must end before using them all


def events(transcript: list[dict], name: str) -> list[dict]:
    return [e for e in transcript if e.get("event") == name]


def assert_loop_handled(turn, ws, server, notice: str) -> list[dict]:
    """Four requests, the fourth holding ``notice``; the session ended on the loop, recorded twice."""
    reqs = server.chat_requests
    assert len(reqs) == 4 and turn.usage.llm_calls == 4
    assert notice not in str(reqs[2]["body"]["messages"]) and notice in str(reqs[3]["body"]["messages"][-1])
    for log in (turn.transcript, records(calls_file(ws))):
        assert [e["count"] for e in events(log, "loop_noticed")] == [3]
        assert [e["count"] for e in events(log, "loop_ended")] == [4]
    end = turn.transcript[-1]
    assert end["event"] == "session_end" and end["stopped"] == "loop" and end["submitted"] is False
    return reqs


def test_the_same_failing_tool_call_is_pointed_out_then_ends_the_session(tmp_path, server, key):
    ws = make_ws(tmp_path / "run" / "ws")
    server.add(*[reply("Reading my notes.", [tool_call("read_file", path="notes/plan.md")]) for _ in range(REPEATS)])
    turn = ToolLoopAgent(model_cfg(server), budget=budget()).initial(ws)
    reqs = assert_loop_handled(turn, ws, server, "3rd time the call read_file(...) failed the same way")
    last = reqs[3]["body"]["messages"][-1]
    assert last["role"] == "tool" and "'notes/plan.md' is not a file" in last["content"]
    assert "write_file" in last["content"] and "submit()" in last["content"]    # what to do instead


def test_a_varied_failing_call_is_no_loop(tmp_path, server, key):
    ws = make_ws(tmp_path / "run" / "ws")
    server.add(*[reply(None, [tool_call("read_file", path=f"notes/plan{i}.md")]) for i in range(4)],
               reply(None, [tool_call("write_file", path="policy/policy.py", content=POLICY)]),
               reply(None, [tool_call("submit")]))
    turn = ToolLoopAgent(model_cfg(server), budget=budget()).initial(ws)
    assert turn.transcript[-1]["submitted"] is True and not events(turn.transcript, "loop_noticed")


def test_the_same_answer_without_code_ends_a_text_protocol_session(tmp_path, server, key):
    ws = make_ws(tmp_path / "run" / "ws")
    server.add(*[reply("I will now write the policy that opens the drawer.") for _ in range(REPEATS)])
    turn = ToolLoopAgent(model_cfg(server), budget=budget(), tool_calling=False).initial(ws)
    reqs = assert_loop_handled(turn, ws, server, "3rd time the same answer failed the same way")
    assert "```python" in reqs[3]["body"]["messages"][-1]["content"]


def test_mini_swe_agent_python_in_bash_gets_the_heredoc_then_ends(tmp_path, server, key):
    pytest.importorskip("minisweagent")
    from clo.agents.mini_swe.agent import MiniSweAgent

    ws = make_ws(tmp_path / "run" / "ws")
    server.add(*[reply("THOUGHT: here is the policy.", [tool_call("bash", command=POLICY)]) for _ in range(REPEATS)])
    turn = MiniSweAgent(model_cfg(server), budget=budget(), train_images=False).initial(ws)
    reqs = assert_loop_handled(turn, ws, server, "3rd time a command holding Python source")
    last = json.loads(reqs[3]["body"]["messages"][-1]["content"])["output"]   # mini-swe-agent's observation
    assert "import: command not found" in last and "cat > policy/policy.py <<'EOF'\n" in last
    assert (ws.policy_dir / "policy.py").read_text() != POLICY      # nothing was ever written
