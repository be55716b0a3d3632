"""Sweeps run through the joblib launcher, submitit's local executor and (extra .[ray]) Ray: one run
directory per job. A real Slurm and a running Ray cluster: tests/test_launchers_engines.py."""
import json
import subprocess
import sys

import importlib.util

import pytest

from clo.job.records import read_results

#: the optional extra `pip install -e '.[ray]'` (in its own environment: it pins cloudpickle 2)
HAS_RAY = importlib.util.find_spec("hydra_plugins.hydra_ray_launcher") is not None

POLICY = '''
import numpy as np
class Policy:
    def __init__(self, interface): pass
    def reset(self, obs): pass
    def act(self, obs):
        a = np.zeros(12); a[6] = -1; a[11] = -1
        return a
'''


def two_job_sweep(tmp_path, launcher, python=sys.executable, env=None):
    """`clo -m <launcher> method=evaluate replicate=0,1` with a tiny policy (one Validation case, 5
    steps), run by ``python``; checks that both runs end done and are counted, each with its own case."""
    policy = tmp_path / "policy"
    policy.mkdir()
    (policy / "policy.py").write_text(POLICY)
    sweep = tmp_path / "sweep"
    cmd = [python, "-m", "clo", "-m", *launcher, "method=evaluate", f"policy={policy}", "split_name=val",
           "split.val=1", "task.horizon=5", "runtime.progress=false", "replicate=0,1",
           f"hydra.sweep.dir={sweep}"]
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    runs = sorted(p.parent for p in sweep.glob("*/run.json"))
    assert len(runs) == 2
    seeds = set()
    for run in runs:
        assert json.loads((run / "run.json").read_text())["status"] == "done"
        df = read_results(run / "results.parquet")
        assert len(df) == 1 and df.split.iloc[0] == "val"
        seeds.add(int(df.seed.iloc[0]))
    assert len(seeds) == 2  # replicates draw their own cases


@pytest.mark.parametrize("launcher", [["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"],
                                      ["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10"],
                                      pytest.param(["hydra/launcher=ray", "+hydra.launcher.ray.init.num_cpus=2"],
                                                   marks=pytest.mark.skipif(not HAS_RAY, reason="extra .[ray] not installed"))])
def test_two_job_sweep(tmp_path, launcher):
    two_job_sweep(tmp_path, launcher)


def test_slurm_template_composes(conf_dir):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from clo.config import register_configs
    register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["hydra/launcher=slurm", "hydra.launcher.partition=cpu"],
                      return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith("SlurmLauncher")
    assert cfg.hydra.launcher.partition == "cpu" and cfg.hydra.launcher.cpus_per_task == 4
