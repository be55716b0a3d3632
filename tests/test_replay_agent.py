"""model=replay, the difficulty probe: config selection, nearest-demo choice, and a real run."""
import importlib.util
import json

import h5py
import numpy as np
import pytest
from omegaconf import OmegaConf

from clo.agents import build_agent
from clo.agents.replay.agent import DATA_FILE, ReplayAgent
from clo.config import ConfigError, job_config
from clo.job.validate import validate
from clo.protocols import Workspace
from clo.sim.spec import neutral_action


def test_model_replay_selects_the_replay_agent(compose):
    cfg = compose(["model=replay"])
    assert (cfg.model.name, cfg.model.backend) == ("replay", "replay")
    job = job_config(cfg)
    validate(job)
    assert isinstance(build_agent(job.agent, model=job.model, seed=0), ReplayAgent)
    assert not job.agent.archives_its_policies
    assert job.method.runs_trusted_code_only(job.model.name)


@pytest.mark.parametrize("overrides, message", [
    (["model=replay", "agent=synth"], "agent=synth works with model=synth"),
    (["model=synth", "agent=replay"], "agent=replay works with model=replay"),
    (["model=replay", "ref=best4"], "reads no references"),
])
def test_contradicting_options_fail_at_start(compose, overrides, message):
    with pytest.raises(ConfigError, match=message):
        validate(job_config(compose(overrides)))


# ---------------------------------------------------------------- synthetic demos
STARTS = [np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0])]


def synthetic_workspace(root, groups=("robot_state",)) -> Workspace:
    """Three demos whose base starts at STARTS[i], with actions of value i (demo i, length 3 + i)."""
    ws = Workspace(root)
    fields = {"robot0_base_pos": {"group": "robot_state"}, "robot0_eef_pos": {"group": "robot_state"},
              "robot0_agentview_left_image": {"group": "rgb"}}
    ws.init({"fields": {k: v for k, v in fields.items() if v["group"] in groups}}, "")
    ws.demos.parent.mkdir(parents=True)
    with h5py.File(ws.demos, "w") as f:
        for i, start in enumerate(STARTS):
            g = f.create_group(f"data/demo_{i}")
            g["actions"] = np.full((3 + i, 12), i / 10)
            g["obs/robot0_base_pos"] = np.tile(start, (3 + i, 1))
            g["obs/robot0_eef_pos"] = np.tile(start + 0.5, (3 + i, 1))
            g["obs/robot0_agentview_left_image"] = np.zeros((1, 2, 2, 3), np.uint8)
    return ws


def load_policy(policy_dir):
    spec = importlib.util.spec_from_file_location("replay_policy_under_test", policy_dir / "policy.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.Policy({})


def replay(policy, base_pos, steps: int) -> tuple[list, str]:
    obs = {"robot0_base_pos": base_pos, "robot0_eef_pos": np.asarray(base_pos) + 0.5}
    policy.reset(obs)
    chosen = policy.phase
    return [policy.act(obs) for _ in range(steps)], chosen


def test_nearest_demo_is_replayed_then_the_neutral_action(tmp_path):
    ws = synthetic_workspace(tmp_path / "ws")
    turn = ReplayAgent().initial(ws)
    assert turn.transcript[0]["state_fields"] == ["robot0_base_pos", "robot0_eef_pos"]
    policy = load_policy(ws.policy_dir)
    for query, expect in (([0.9, 0.1, 0.0], 1), ([0.1, 1.5, 0.0], 2), ([-0.2, 0.0, 0.0], 0)):
        actions, chosen = replay(policy, query, 3 + expect + 2)
        assert chosen == f"replay demo_{expect}"
        np.testing.assert_array_equal(actions[:3 + expect], np.full((3 + expect, 12), expect / 10))
        np.testing.assert_array_equal(actions[-1], neutral_action())
        assert policy.phase == f"hold after demo_{expect}"


def test_without_state_fields_it_replays_demo_0(tmp_path):
    ws = synthetic_workspace(tmp_path / "ws", groups=("rgb",))
    ReplayAgent().initial(ws)
    assert json.loads((ws.policy_dir / DATA_FILE).read_text())["state_fields"] == []
    _, chosen = replay(load_policy(ws.policy_dir), [0.0, 2.0, 0.0], 1)
    assert chosen == "replay demo_0"


def test_later_generations_leave_the_package_unchanged(tmp_path):
    ws = synthetic_workspace(tmp_path / "ws")
    agent = ReplayAgent()
    agent.initial(ws)
    before = {p.name: p.read_bytes() for p in ws.policy_dir.iterdir()}
    for turn in (agent.improve(ws), agent.repair(ws)):
        assert "package unchanged" in turn.transcript[0]["decision"]
    assert {p.name: p.read_bytes() for p in ws.policy_dir.iterdir()} == before


# ---------------------------------------------------------------- a real run
@pytest.mark.slow
def test_real_run_replays_each_train_case_own_demo(compose, tmp_path):
    from clo.job.runner import run_job
    cfg = compose(["model=replay", "split.train=2", "split.val=1", "split.test=2", "budget.generations=1",
                   "runtime.progress=false", f"archive_root={tmp_path / 'archives'}"])
    run = tmp_path / "run"
    summary = run_job(cfg, run, tmp_path)
    assert summary["outcome"] == "policy_selected" and summary["archive_exports"] == {}
    assert not (tmp_path / "archives").exists()
    policy = run / "selected" / "policy"
    assert (policy / "policy.py").is_file() and (policy / DATA_FILE).is_file()
    traces = np.load(run / "workspace" / "feedback" / "g01" / "train_traces.npz")
    with h5py.File(run / "workspace" / "demos" / "demos.hdf5", "r") as f:
        demo_actions = [f[f"data/demo_{i}/actions"][()] for i in range(2)]
    for case_id in (0, 1):  # a Train case starts where its own demo did: that demo is nearest
        assert set(traces[f"case_{case_id}_phase"]) == {f"replay demo_{case_id}"}
        sent = traces[f"case_{case_id}_actions"]
        np.testing.assert_allclose(sent, np.round(demo_actions[case_id][:len(sent)], 4), atol=1e-12)
    episodes = json.loads((run / "generations" / "g01" / "train_episodes.json").read_text())
    assert all(e["success"] for e in episodes)  # open-loop replay of its own demo repeats it


def test_table1_preset_sweeps_replay_beside_synth(compose, conf_dir):
    """experiment=table1_source has a replay job per task and replicate; each composes and validates
    (its ref=none suits the probe) and none exports an archive."""
    preset = OmegaConf.load(conf_dir / "experiment" / "table1_source.yaml")
    assert preset.hydra.sweeper.params.model.split(",") == ["synth", "replay"]
    job = job_config(compose(["experiment=table1_source", "model=replay", "task=open_drawer", "replicate=1"]))
    validate(job)
    assert isinstance(build_agent(job.agent), ReplayAgent) and not job.agent.archives_its_policies
