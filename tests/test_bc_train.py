"""clo.bc: robomimic's BC-Transformer trained on demos in clo's HDF5 layout, resumed, and run as a
policy package (policy.py imported from its folder, outside the sandbox)."""

import importlib.util
import json
import shutil
import sys
from dataclasses import asdict

import h5py
import numpy as np
import pytest

import clo.bc  # noqa: E402,F401  first: marks triton absent before torch loads (clo/bc/__init__.py)
pytest.importorskip("robomimic")

from clo.demos import hdf5  # noqa: E402
from clo.demos.hdf5 import record_demos  # noqa: E402
from clo.sim.cases import make_cases  # noqa: E402
from clo.sim.spec import POLICY_CAMERAS  # noqa: E402

CAMERAS = [f"{c}_image" for c in POLICY_CAMERAS]
LOW_DIM = [
    "robot0_base_to_eef_pos",
    "robot0_base_to_eef_quat",
    "robot0_base_pos",
    "robot0_base_quat",
    "robot0_gripper_qpos",
]
SHAPES = {
    "robot0_base_to_eef_pos": 3,
    "robot0_base_to_eef_quat": 4,
    "robot0_base_pos": 3,
    "robot0_base_quat": 4,
    "robot0_gripper_qpos": 2,
}
SIZE = 32  # recorded size; the tiny schedule trains at half of it (block mean on load)


def tiny_schedule(epochs: int, image_size: int = SIZE // 2) -> dict:
    return dict(
        epochs=epochs,
        batch_size=4,
        steps_per_epoch=2,
        context_length=3,
        backbone="ShallowConv",
        embed_dim=32,
        num_layers=1,
        num_heads=2,
        lr=1e-4,
        device="cpu",
        num_data_workers=0,
        image_size=image_size,
    )


def synthetic_recorder(n: int):
    """record_episode without a simulator: random state and images, camera fields at every step."""

    def record_episode(env, case, builder_kw, camera_fields=()):
        rng = np.random.default_rng(case.case_id)
        rows = [{k: rng.normal(size=d) for k, d in SHAPES.items()} for _ in range(n)]
        frames = {k: rng.integers(0, 256, (n, SIZE, SIZE, 3), dtype=np.uint8) for k in camera_fields}
        ep = {
            "states": np.zeros((n, 4)),
            "actions": rng.uniform(-1, 1, (n, 12)),
            "rows": rows,
            "initial": {},
            "frames": frames,
            "latches": ["{}"] * n,
            "model_file": "<mujoco/>",
            "geom_table": "[]",
            "ep_meta": json.dumps({"case": asdict(case)}),
        }
        return ep, True

    return record_episode


@pytest.fixture(scope="module")
def synthetic_demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("bc") / "demos.hdf5"
    mp = pytest.MonkeyPatch()
    mp.setattr(hdf5, "record_episode", synthetic_recorder(9))
    record_demos(None, make_cases("OpenDrawer", "train", 2), path, camera_fields=tuple(CAMERAS))
    mp.undo()
    return path


def load_package(ckpt, folder):
    """The policy package as clo ships it: policy.py and checkpoint.pth in one folder."""
    from clo.bc.policy_package import policy as source

    folder.mkdir()
    text = open(source.__file__).read()
    assert "import clo" not in text and "from clo" not in text  # stand-alone in the sandbox
    shutil.copy(source.__file__, folder / "policy.py")
    shutil.copy(ckpt, folder / "checkpoint.pth")
    spec = importlib.util.spec_from_file_location("bc_package_policy", folder / "policy.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def check_actions(mod, demos, obs_size=SIZE):
    policy = mod.Policy({"action_dim": 12})
    with h5py.File(demos, "r") as f:
        g = f["data/demo_0/obs"]
        for t in range(4):
            obs = {k: g[k][t] for k in LOW_DIM + CAMERAS}
            if obs_size != SIZE:
                obs = {
                    k: np.repeat(np.repeat(v, obs_size // SIZE, 0), obs_size // SIZE, 1) if k in CAMERAS else v
                    for k, v in obs.items()
                }
            if t == 0:
                policy.reset(obs)
            a = policy.act(obs)
            assert a.shape == (12,) and np.isfinite(a).all() and np.abs(a).max() <= 1


def test_demo_file_loads_with_robomimic(synthetic_demos):
    import robomimic.utils.file_utils as FileUtils
    import robomimic.utils.obs_utils as ObsUtils
    from robomimic.utils.dataset import SequenceDataset

    ObsUtils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": LOW_DIM, "rgb": CAMERAS}})
    meta = FileUtils.get_shape_metadata_from_dataset(str(synthetic_demos), all_obs_keys=LOW_DIM + CAMERAS)
    assert meta["ac_dim"] == 12 and meta["all_shapes"][CAMERAS[0]] == [3, SIZE, SIZE]
    assert FileUtils.get_env_metadata_from_dataset(str(synthetic_demos))["env_name"] == "OpenDrawer"
    data = SequenceDataset(
        str(synthetic_demos),
        LOW_DIM + CAMERAS,
        ["actions"],
        frame_stack=3,
        hdf5_cache_mode="low_dim",
        load_next_obs=False,
    )
    assert len(data) == 18 and data[0]["obs"][CAMERAS[0]].shape == (3, SIZE, SIZE, 3)
    with h5py.File(synthetic_demos, "r") as f:
        assert f["data"].attrs["total"] == 18 and f["data/demo_1"].attrs["num_samples"] == 9


def test_train_resume_and_run_the_package(synthetic_demos, tmp_path):
    import robomimic.utils.file_utils as FileUtils
    from clo.bc.train import train_bc

    first = train_bc(synthetic_demos, tmp_path / "bc", tiny_schedule(1), CAMERAS, LOW_DIM, progress=False)
    assert first["epochs"] == 1 and first["resumed_from_epoch"] == 0 and first["parameters"] > 0
    assert first["checkpoint"].endswith("checkpoints/epoch_001.pth")
    second = train_bc(synthetic_demos, tmp_path / "bc", tiny_schedule(2), CAMERAS, LOW_DIM, progress=False)
    assert second["resumed_from_epoch"] == 1 and second["epochs"] == 2 and second["train_s"] > first["train_s"]
    ckpts = sorted(p.name for p in (tmp_path / "bc" / "checkpoints").glob("*.pth"))
    assert ckpts == ["epoch_001.pth", "epoch_002.pth"]
    state = json.loads((tmp_path / "bc" / "checkpoints" / "train_state.json").read_text())
    assert state["epochs"] == 2 and state["train_s"] == pytest.approx(second["train_s"])
    again = train_bc(synthetic_demos, tmp_path / "bc", tiny_schedule(2), CAMERAS, LOW_DIM, progress=False)
    assert again["resumed_from_epoch"] == 2 and again["train_s"] == pytest.approx(second["train_s"])
    model, ckpt = FileUtils.policy_from_checkpoint(ckpt_path=second["checkpoint"], device="cpu")
    assert ckpt["shape_metadata"]["all_shapes"][CAMERAS[0]] == [3, SIZE // 2, SIZE // 2]
    mod = load_package(second["checkpoint"], tmp_path / "package")
    check_actions(mod, synthetic_demos)  # runtime images at the recorded size, halved by block_mean
    check_actions(mod, synthetic_demos, obs_size=2 * SIZE)  # larger runtime images: block_mean by 4
    sys.modules.pop("bc_package_policy", None)


def test_block_mean_is_the_mean_of_each_block():
    from clo.bc.policy_package.policy import block_mean

    img = np.arange(4 * 4 * 3, dtype=np.uint8).reshape(4, 4, 3)
    out = block_mean(img, 2)
    assert out.shape == (2, 2, 3) and out.dtype == np.uint8
    assert out[0, 0, 0] == round(np.mean(img[:2, :2, 0]))
    assert block_mean(img[None], 4).shape == (1, 4, 4, 3)
    with pytest.raises(ValueError):
        block_mean(img, 3)


@pytest.mark.slow
def test_real_demos_train_and_act(drawer_env, tmp_path):
    """Two real OpenDrawer demos with the three cameras at every step, one epoch, the package acts."""
    from clo.bc.train import train_bc

    path = tmp_path / "demos.hdf5"
    records = record_demos(
        drawer_env,
        make_cases("OpenDrawer", "train", 2),
        path,
        builder_kw={"height": SIZE, "width": SIZE},
        camera_fields=tuple(CAMERAS),
    )
    with h5py.File(path, "r") as f:
        for i, rec in enumerate(records):
            g = f[f"data/demo_{i}"]
            assert g["obs"][CAMERAS[0]].shape == (rec.steps, SIZE, SIZE, 3) == (len(g["actions"]), SIZE, SIZE, 3)
            assert g["obs/robot0_agentview_left_depth"].shape == (1, SIZE, SIZE)  # other cameras: step 0 only
    result = train_bc(path, tmp_path / "bc", tiny_schedule(1, SIZE), CAMERAS, LOW_DIM, progress=False)
    check_actions(load_package(result["checkpoint"], tmp_path / "package"), path)
    sys.modules.pop("bc_package_policy", None)
