import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

# the multirun_analysis tests' synthetic sweeps (source_sweep, ablation_sweep, transfer_sweep)
from analysis_sweeps import ablation_sweep, source_sweep, transfer_sweep  # noqa: E402, F401


@pytest.fixture(scope="session")
def conf_dir():
    from clo.config import CONF_DIR
    return CONF_DIR


@pytest.fixture(scope="session")
def compose(conf_dir):
    """compose(overrides) -> a config composed exactly as `clo overrides...` would."""
    from hydra import compose as hydra_compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from clo.config import register_configs

    register_configs()

    def _compose(overrides=()):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
            return hydra_compose(config_name="config", overrides=list(overrides))
    return _compose


@pytest.fixture(scope="session")
def drawer_env():
    from clo.sim.cases import make_case
    from clo.sim.tasks.open_drawer import OpenDrawer
    return OpenDrawer(make_case("OpenDrawer", "train", 0))


@pytest.fixture
def key(monkeypatch):
    """The test API key, set in the environment variable the LLM test configs name."""
    from llm_server import KEY_ENV, SECRET
    monkeypatch.setenv(KEY_ENV, SECRET)
    return SECRET


@pytest.fixture
def server():
    """A scripted OpenAI-compatible server on 127.0.0.1 (tests/llm_server.py)."""
    from llm_server import FakeLLMServer
    with FakeLLMServer() as s:
        yield s


@pytest.fixture(scope="session")
def smoke(tmp_path_factory):
    """One `clo -m experiment=smoke` per session (tests/test_smoke_sweep.py, tests/test_report_browser.py):
    (sweep directory, the analysis's written files)."""
    import subprocess
    import sys

    from multirun_analysis import analyze

    root = tmp_path_factory.mktemp("smoke")
    sweep = root / "sweep"
    cmd = [sys.executable, "-m", "clo", "-m", "experiment=smoke", f"hydra.sweep.dir={sweep}",
           "runtime.progress=false"]
    done = subprocess.run(cmd, cwd=root, env=dict(os.environ, PYTHONUNBUFFERED="1"), capture_output=True,
                          text=True, timeout=3600)
    assert done.returncode == 0, done.stderr[-4000:]
    assert not (root / "outputs").exists(), "a moved sweep left files in ./outputs"  # the archives follow the sweep
    return sweep, analyze([sweep], root / "analysis")
