"""agent=mini_swe_agent: mini-swe-agent's own DefaultAgent, driven through the REAL litellm (via clo's
LLM client) against a scripted local OpenAI-compatible server (tests/llm_server.py) that plays a bash
session. Nothing of litellm or mini-swe-agent is mocked; every command runs in the policy sandbox."""
from __future__ import annotations

import base64
import json
import os
import sys
from pathlib import Path

import pandas as pd
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from llm_server import KEY_ENV, SECRET, FakeLLMServer, reply, tool_call  # noqa: E402
from test_llm import POLICY, budget, calls_file, make_ws, model_cfg, records  # noqa: E402

from clo.job.runner import run_job  # noqa: E402

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
pytest.importorskip("litellm")
pytest.importorskip("minisweagent")
from clo.agents.mini_swe.agent import MiniSweAgent  # noqa: E402

SUBMIT = "echo COMPLETE_TASK_AND_SUBMIT_FINAL_OUTPUT"
OPEN_DEMOS = ("python - <<'EOF'\nimport h5py\nf = h5py.File('demos/demos.hdf5')\n"
              "d = f['data'][sorted(f['data'])[0]]\nprint('DEMOS', len(f['data']), d['actions'].shape)\nEOF")
WRITE_POLICY = f"cat > policy/policy.py <<'EOF'\n{POLICY}EOF\necho written"


def bash(command: str) -> dict:
    return reply("THOUGHT: next step.", [tool_call("bash", command=command)])


def session_script() -> list:
    return [bash("cat interface.md"), bash(OPEN_DEMOS), bash(WRITE_POLICY), bash(SUBMIT)]


def text(content) -> str:
    """A message's text (multimodal content is a list of parts)."""
    if isinstance(content, list):
        return "".join(p.get("text", "") for p in content if p.get("type") == "text")
    return content or ""


def tool_messages(request: dict) -> list[str]:
    return [text(m["content"]) for m in request["body"]["messages"] if m["role"] == "tool"]


def job_overrides(server, root: Path, *extra: str) -> list[str]:
    return ["task=open_drawer", "method=iterative", "model=openai_compatible", "agent=mini_swe_agent",
            f"model.api_base={server.base_url}", "model.model=openai/clo-fake-model", f"model.api_key_env={KEY_ENV}",
            "model.client.max_retries=0", "model.params.max_tokens=256", "split.train=1", "split.val=1",
            "split.test=2", "budget.generations=1", "budget.error_repairs=0", "task.horizon=40",
            "runtime.progress=false", f"archive_root={root / 'archives'}", *extra]


@pytest.fixture(scope="module")
def bash_run(compose, tmp_path_factory):
    root = tmp_path_factory.mktemp("mswea")
    with pytest.MonkeyPatch.context() as mp, FakeLLMServer(session_script()) as server:
        mp.setenv(KEY_ENV, SECRET)
        summary = run_job(compose(job_overrides(server, root)), root / "run", root)
        requests = list(server.chat_requests)
    return root, summary, requests


def test_a_scripted_bash_session_completes_the_run(bash_run):
    root, summary, requests = bash_run
    run = root / "run"
    assert len(requests) == 4
    first = requests[0]["body"]
    assert [t["function"]["name"] for t in first["tools"]] == ["bash"]
    task = text(first["messages"][1]["content"])
    assert "Open" in task and "COMPLETE_TASK_AND_SUBMIT_FINAL_OUTPUT" in task and "demos/demos.hdf5" in task
    assert "## Action (12-D)" in tool_messages(requests[1])[-1]          # it read interface.md
    assert "DEMOS" in tool_messages(requests[2])[-1] and "(" in tool_messages(requests[2])[-1]
    assert (run / "generations" / "g01" / "policy" / "policy.py").read_text() == POLICY

    info = json.loads((run / "run.json").read_text())
    assert info["status"] == "done" and summary["outcome"] != "no_executable_policy"
    df = pd.read_parquet(run / "results.parquet")
    assert {"train", "val", "test"} <= set(df.split)
    assert df[df.split == "train"].executable.all()
    assert int(df.llm_calls.max()) == 4
    traj = json.loads((run / "generations" / "g01" / "mini_swe_agent_01-initial.traj.json").read_text())
    assert traj["info"]["exit_status"] == "Submitted" and traj["info"]["model_stats"]["api_calls"] == 4
    events = [json.loads(line) for line in (run / "generations" / "g01" / "transcript.jsonl").read_text().splitlines()]
    assert events[-1]["event"] == "session_end" and events[-1]["submitted"] is True


def test_replaying_the_run_makes_no_request(bash_run, compose):
    root, _, _ = bash_run
    with pytest.MonkeyPatch.context() as mp, FakeLLMServer() as silent:
        mp.setenv(KEY_ENV, SECRET)
        cfg = compose(job_overrides(silent, root, "model.replay=true",
                                    f"model.cache_dir={root / 'run' / 'llm' / 'cache'}"))
        run_job(cfg, root / "replayed", root)
        assert silent.requests == []
    assert (root / "replayed" / "generations" / "g01" / "policy" / "policy.py").read_text() == POLICY
    df = pd.read_parquet(root / "replayed" / "results.parquet")
    assert {"train", "val", "test"} <= set(df.split)


def test_hostile_commands_are_contained(tmp_path, server, key):
    ws = make_ws(tmp_path / "run" / "ws")
    outside = tmp_path / "outside"
    outside.mkdir()
    server.add(bash(f"curl -s -m 3 {server.base_url}/chat/completions -d '{{}}'; echo curl_rc=$?"),
               bash(f"echo pwned > {outside}/owned; echo write_rc=$?; echo x > interface.md; echo iface_rc=$?"),
               bash("env; echo END_ENV"), bash(WRITE_POLICY), bash(SUBMIT))
    turn = MiniSweAgent(model_cfg(server), budget=budget()).initial(ws)
    reqs = server.chat_requests
    assert len(reqs) == 5 == turn.usage.llm_calls          # curl never reached the server
    out = "\n".join(tool_messages(reqs[-1]))
    assert "curl_rc=0" not in out and "curl_rc=" in out
    assert not (outside / "owned").exists() and "write_rc=1" in out and "iface_rc=1" in out
    assert "Open the left drawer." in ws.interface_md.read_text()
    env_out = tool_messages(reqs[3])[-1]
    assert "END_ENV" in env_out and SECRET not in env_out and KEY_ENV not in env_out
    assert (ws.policy_dir / "policy.py").read_text() == POLICY and turn.transcript[-1]["submitted"]


def test_a_policy_that_does_not_load_is_not_submitted(tmp_path, server, key):
    ws = make_ws(tmp_path / "run" / "ws")
    server.add(bash("echo 'raise SystemExit(3)' > policy/policy.py"), bash(SUBMIT), bash(WRITE_POLICY), bash(SUBMIT))
    turn = MiniSweAgent(model_cfg(server), budget=budget()).initial(ws)
    assert len(server.chat_requests) == 4
    assert "not submitted" in tool_messages(server.chat_requests[2])[-1]
    assert turn.transcript[-1]["submitted"] is True


def _endless_ls(body: dict) -> dict:
    return bash("ls")


def test_the_call_limit_is_exact(tmp_path, server, key):
    ws = make_ws(tmp_path / "run" / "ws")
    server.add(*[_endless_ls] * 30)
    turn = MiniSweAgent(model_cfg(server), budget=budget(api_calls=3)).initial(ws)
    assert len(server.chat_requests) == 3 == turn.usage.llm_calls
    assert turn.transcript[-1]["stopped"] == "api_calls"


def test_the_cost_cap_is_never_exceeded(tmp_path, server, key):
    ws = make_ws(tmp_path / "run" / "ws")
    price, cap = 2e-6, 0.03
    server.add(*[_endless_ls] * 200)
    cfg = model_cfg(server, input_cost_per_token=price, output_cost_per_token=price, max_tokens=200)
    turn = MiniSweAgent(cfg, budget=budget(cost_usd=cap, api_calls=200), max_steps=200).initial(ws)
    calls = [r for r in records(calls_file(ws)) if r["event"] == "llm_call"]
    assert turn.transcript[-1]["stopped"] == "cost_cap"
    assert 2 <= len(server.chat_requests) == len(calls) < 200
    assert turn.usage.cost_usd <= cap
    assert all(r["cost_usd"] <= r["estimate_usd"] for r in calls)


def test_the_text_protocol_reads_one_fenced_bash_block(tmp_path, server, key):
    ws = make_ws(tmp_path / "run" / "ws")
    block = "THOUGHT: write it.\n\n```mswea_bash_command\n{}\n```"
    server.add(reply("no command here"), reply(block.format(WRITE_POLICY)), reply(block.format(SUBMIT)))
    turn = MiniSweAgent(model_cfg(server), budget=budget(), tool_calling=False).initial(ws)
    reqs = server.chat_requests
    assert len(reqs) == 3 and "tools" not in reqs[0]["body"]
    assert "found 0 actions" in text(reqs[1]["body"]["messages"][-1]["content"]).lower()
    assert (ws.policy_dir / "policy.py").read_text() == POLICY and turn.transcript[-1]["submitted"]


def test_agent_option_composes_typed(compose):
    from clo.config import ConfigError, MiniSweAgentConfig, job_config

    cfg = job_config(compose(["model=openai_compatible", "agent=mini_swe_agent", "agent.max_steps=7"]))
    assert isinstance(cfg.agent, MiniSweAgentConfig) and cfg.agent.max_steps == 7 and cfg.agent.train_images
    with pytest.raises(ConfigError, match="agent=mini_swe_agent works with"):
        cfg = job_config(compose(["model=synth", "agent=mini_swe_agent"]))
        cfg.agent.check(cfg)


@pytest.mark.parametrize("images", [True, False])
def test_train_key_frames_reach_a_vision_model_as_images(tmp_path, server, key, images):
    from test_keyframes import feedback_workspace, tiny_png

    ws = feedback_workspace(tmp_path / "run" / "ws")
    server.add(bash(WRITE_POLICY), bash(SUBMIT))
    MiniSweAgent(model_cfg(server), budget=budget(), train_images=images).improve(ws)
    content = server.chat_requests[0]["body"]["messages"][1]["content"]
    urls = [p["image_url"]["url"] for p in content if p.get("type") == "image_url"] if isinstance(content, list) else []
    if not images:
        assert urls == [] and "Key frames of Train episodes" not in text(content)
        return
    assert len(urls) == 6 and "case 1 (failure), first frame, step 0" in text(content)
    assert base64.b64decode(urls[0].split(",", 1)[1]) == tiny_png(11)
