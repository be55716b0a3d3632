"""The tool loop's workspace tools, and the model/agent configs and import hygiene of the LLM
backend."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from llm_server import KEY_ENV, SECRET  # noqa: E402

from clo.agents.tools.agent import ToolLoopAgent  # noqa: E402
from clo.agents.tools.workspace_tools import WorkspaceTools, extract_policy  # noqa: E402
from clo.llm import LLMClient, SessionStopped, check_credentials, provider_params  # noqa: E402
from clo.llm.options import MISPLACED  # noqa: E402

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")  # as clo.llm.backend does: never fetch it
pytest.importorskip("litellm")
from llm_helpers import budget, make_ws, model_cfg  # noqa: E402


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
