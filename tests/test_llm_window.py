"""Sessions that fit the model's context window: a window the local server ENFORCES (HTTP 400
context_length_exceeded, tests/llm_server.py), a repair session whose history grows past it, and
both scaffolds (agent=tools, agent=mini_swe_agent) condensing older turns and still submitting."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from llm_helpers import POLICY, budget, calls_file, make_ws, model_cfg, records  # noqa: E402
from llm_server import FakeLLMServer, prompt_tokens, reply, tool_call  # noqa: E402

from clo.agents.tools.agent import ToolLoopAgent  # noqa: E402
from clo.protocols import Workspace  # noqa: E402

WINDOW = 8192
BROKEN = POLICY.replace("a[6] = -1.0", "a[6] = -1.0 / self.zero")
PAGE = 3600      # characters the model reads per turn (~900 tokens, as seen with a real 8k model)
PAGES = 12       # about 11k tokens of outputs: the history cannot fit without condensing


def repair_ws(root: Path) -> Workspace:
    """A workspace whose generation 1 raised on Train, and a long Train log to read."""
    ws = make_ws(root)
    (ws.policy_dir / "policy.py").write_text(BROKEN)
    fb = ws.feedback(1)
    fb.mkdir(parents=True)
    tb = ("Traceback (most recent call last):\n  File \"policy/policy.py\", line 14, in act\n"
          "AttributeError: 'Policy' object has no attribute 'zero'")
    (fb / "train_episodes.json").write_text(json.dumps([
        {"case_id": 0, "success": False, "steps": 1, "horizon": 750, "error": "AttributeError: zero",
         "error_kind": "exception", "error_step": 0, "traceback": tb, "phase_sequence": ["approach"]}]))
    lines = [f"step {i:04d} phase={'approach' if i < 400 else 'grasp'} eef=[{0.1 * i:.3f}, {0.37 - 0.001 * i:.3f}, "
             f"{0.9 + 0.0005 * i:.4f}] gripper={(-1) ** (i // 50):+d} contact={int(i % 97 == 0)}" for i in range(900)]
    (fb / "train_log.txt").write_text("\n".join(lines))
    ws.set_current(generation=1, revise_from=1, reason="repair")
    return ws


def reading_script() -> list:
    reads = [reply(f"Reading the log, part {k + 1}.", [tool_call("read_file", path="feedback/g01/train_log.txt",
                                                                 offset=k * PAGE)]) for k in range(PAGES)]
    return [*reads, reply("Fixing the division.", [tool_call("write_file", path="policy/policy.py", content=POLICY)]),
            reply(None, [tool_call("submit", notes="removed the division by an undefined attribute")])]


def text(content) -> str:
    if isinstance(content, list):
        return "".join(p.get("text", "") for p in content if p.get("type") == "text")
    return content or ""


def condensed(events: list[dict]) -> list[dict]:
    """The condensation records (without the call log's time and session)."""
    return [{k: v for k, v in e.items() if k not in ("time", "session")} for e in events
            if e.get("event") == "context_condensed"]


def test_a_repair_session_fits_an_enforced_8k_window_and_submits(tmp_path, key):
    ws = repair_ws(tmp_path / "run" / "ws")
    with FakeLLMServer(reading_script(), context_window=WINDOW) as server:
        agent = ToolLoopAgent(model_cfg(server, context_window=WINDOW), budget=budget(api_calls=40),
                              max_tool_output_chars=PAGE)
        turn = agent.repair(ws)
        reqs = server.chat_requests
    read = sum(len(e["result"]) for e in turn.transcript if e.get("event") == "tool")
    assert read // 4 > WINDOW                                   # the outputs alone overflow the window
    assert len(reqs) == PAGES + 2 and not any(r["rejected"] for r in reqs)
    assert max(prompt_tokens(r["body"]) + r["body"]["max_tokens"] for r in reqs) <= WINDOW
    end = turn.transcript[-1]
    assert end["submitted"] is True and end["stopped"] is None
    assert (ws.policy_dir / "policy.py").read_text() == POLICY

    steps = condensed(turn.transcript)
    assert steps and steps == condensed(records(calls_file(ws)))  # the call log holds the same records
    assert all(s["tokens_after"] < s["tokens_before"] and s["elided"] and s["cause"] == "window" for s in steps)
    assert any(s["turns_left_out"] for s in steps)

    last = reqs[-1]["body"]["messages"]
    task = text(last[1]["content"])
    assert last[0]["role"] == "system" and "Open the left drawer." in task      # the instruction
    assert "## Action (12-D)" in task and "AttributeError" in task              # interface, the feedback
    assert "policy/policy.py now holds" in task and "self.zero" in task          # the policy as it was then
    assert json.loads(last[-2]["tool_calls"][0]["function"]["arguments"])["content"] == POLICY  # the current one
    assert last[-1]["content"].startswith("wrote policy/policy.py")              # the latest feedback
    assert "characters elided to fit the context window" in json.dumps(last)


def test_text_protocol_repairs_elide_superseded_versions_and_submit(tmp_path, key):
    ws = repair_ws(tmp_path / "run" / "ws")
    table = "\n".join(f"    # gain[{i}] = {0.013 * i:.4f}, offset[{i}] = {0.7 - 0.002 * i:.4f}" for i in range(60))

    def attempt(k: int) -> str:   # a full, long policy.py that fails the check its own way
        code = POLICY.replace("        self.dim = ", f"{table}\n        raise ValueError('attempt {k}')\n        self.dim = ")
        return f"Version {k}:\n```python\n{code}```"
    script = [reply(attempt(k)) for k in range(PAGES)] + [reply(f"Fixed.\n```python\n{POLICY}```")]
    with FakeLLMServer(script, context_window=WINDOW) as server:
        turn = ToolLoopAgent(model_cfg(server, context_window=WINDOW), budget=budget(api_calls=40),
                             tool_calling=False).repair(ws)
        reqs = server.chat_requests
    assert len(reqs) == PAGES + 1 and not any(r["rejected"] for r in reqs)
    assert turn.transcript[-1]["submitted"] is True and (ws.policy_dir / "policy.py").read_text() == POLICY
    assert condensed(turn.transcript)
    last = reqs[-1]["body"]["messages"]
    assert f"attempt {PAGES - 1}" in last[-1]["content"]                        # the latest feedback
    assert f"raise ValueError('attempt {PAGES - 1}')" in last[-2]["content"]    # the current version, whole
    assert "policy/policy.py holds the version of the latest turn" in last[1]["content"]
    assert json.dumps(last).count("gain[30]") == 1                            # no superseded version whole
    assert any("answer" in e for s in condensed(turn.transcript) for e in s["elided"])


def test_the_servers_rejection_condenses_a_window_the_client_does_not_know_and_replays(tmp_path, key):
    ws = repair_ws(tmp_path / "run" / "ws")
    agent = dict(budget=budget(api_calls=40), max_tool_output_chars=PAGE)
    with FakeLLMServer(reading_script(), context_window=WINDOW) as server:
        turn = ToolLoopAgent(model_cfg(server), **agent).repair(ws)
        reqs = server.chat_requests
    rejected = [r for r in reqs if r["rejected"]]
    assert rejected and len(reqs) - len(rejected) == PAGES + 2    # each rejected turn was sent again
    assert turn.transcript[-1]["submitted"] is True
    assert [s["cause"] for s in condensed(turn.transcript)][0] == "provider_rejected"

    again = repair_ws(tmp_path / "replayed" / "ws")    # the rejections were never cached: replay condenses alike
    with FakeLLMServer() as silent:
        replayed = ToolLoopAgent(model_cfg(silent), cache_dir=tmp_path / "run" / "llm" / "cache", replay=True,
                                 **agent).repair(again)
        assert silent.requests == []
    assert replayed.transcript[-1]["submitted"] is True and (again.policy_dir / "policy.py").read_text() == POLICY
    assert [s["cause"] for s in condensed(replayed.transcript)][0] == "replay_miss"


def test_a_task_message_larger_than_the_window_stops_before_any_request(tmp_path, server, key):
    ws = make_ws(tmp_path / "run" / "ws")
    turn = ToolLoopAgent(model_cfg(server, context_window=1200), budget=budget()).initial(ws)
    assert server.chat_requests == []
    stop = next(e for e in turn.transcript if e["event"] == "session_stopped")
    assert stop["kind"] == "context_window" and "model.client.context_window" in stop["reason"]


def test_mini_swe_agent_fits_the_window_too(tmp_path, key):
    pytest.importorskip("minisweagent")
    from clo.agents.mini_swe.agent import MiniSweAgent

    def bash(command: str) -> dict:
        return reply("THOUGHT: next step.", [tool_call("bash", command=command)])

    ws = repair_ws(tmp_path / "run" / "ws")
    reads = [bash(f"tail -c +{k * PAGE + 1} feedback/g01/train_log.txt | head -c {PAGE}") for k in range(PAGES)]
    write = bash(f"cat > policy/policy.py <<'EOF'\n{POLICY}EOF")
    with FakeLLMServer([*reads, write, bash("echo COMPLETE_TASK_AND_SUBMIT_FINAL_OUTPUT")],
                       context_window=WINDOW) as server:
        turn = MiniSweAgent(model_cfg(server, context_window=WINDOW), budget=budget(api_calls=40),
                            train_images=False).repair(ws)
        reqs = server.chat_requests
    assert len(reqs) == PAGES + 2 and not any(r["rejected"] for r in reqs)
    assert turn.transcript[-1]["submitted"] is True
    assert (ws.policy_dir / "policy.py").read_text() == POLICY
    steps = condensed(turn.transcript)
    assert steps and all(s["tokens_after"] < s["tokens_before"] for s in steps)
    assert "Open the left drawer." in text(reqs[-1]["body"]["messages"][1]["content"])
