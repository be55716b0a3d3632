"""OpenDrawer: success predicate, handles, scripted expert, demos in RoboCasa's layout, replay."""
import json
import xml.etree.ElementTree as ET

import h5py
import mujoco
import pytest

from clo.demos.experts import make_expert
from clo.demos.hdf5 import record_demos, replay_demo
from clo.sim import fixtures as fx
from clo.sim.cases import make_case, make_cases
from clo.sim.handles import HANDLE_TYPES
from clo.sim.registry import get_task
from clo.sim.tasks.open_drawer import OPEN_SUCCESS, drawer_open_fraction


def test_open_fraction_formula():
    assert drawer_open_fraction(0.0, 0.5) == 0.0
    assert drawer_open_fraction(-0.55 * 0.5, 0.5) == pytest.approx(1.0)
    assert drawer_open_fraction(-0.5 * 0.55 * 0.5, 0.5) == pytest.approx(0.5)


def test_success_predicate_by_joint_value(drawer_env):
    env = drawer_env
    env.reset_to_case(make_case("OpenDrawer", "val", 0))
    assert not env.check_success()
    depth = env.drawer.drawer_depth
    for fraction, expected in ((0.94, False), (0.96, True), (1.0, True), (0.0, False)):
        env.set_joint_qpos(env.drawer.joint_name, -fraction * 0.55 * depth)
        assert env.open_fraction() == pytest.approx(fraction)
        assert env.check_success() is expected
    assert OPEN_SUCCESS == 0.95 and get_task(env.task_name).horizon == 750


def test_instruction_names_the_side(drawer_env):
    sides = set()
    for i in range(6):
        drawer_env.reset_to_case(make_case("OpenDrawer", "train", i))
        side = drawer_env.layout.meta["drawer_side"]
        sides.add(side)
        assert drawer_env.instruction() == f"Open the {side} drawer."
    assert sides == {"left", "right"}


@pytest.mark.slow
def test_expert_opens_the_drawer_on_fresh_cases(drawer_env):
    env, wins = drawer_env, 0
    for case in make_cases("OpenDrawer", "train", 20, start=20):  # fresh dev cases, every handle type
        env.reset_to_case(case)
        expert = make_expert(env)
        wins += any(env.step_action(expert.act()) for _ in range(get_task(env.task_name).horizon))
    assert wins >= 18, f"expert succeeded on {wins}/20"


@pytest.mark.slow
def test_demos_in_robocasa_layout_replay_to_success(drawer_env, tmp_path, monkeypatch):
    path = tmp_path / "demos.hdf5"
    cases = make_cases("OpenDrawer", "train", 2)
    record_demos(drawer_env, cases, path)
    with h5py.File(path, "r") as f:
        assert "env_args" in f["data"].attrs
        for i, case in enumerate(cases):
            g = f["data"][f"demo_{i}"]
            assert len(g["states"]) == len(g["actions"]) == g.attrs["num_samples"]
            assert g["actions"].shape[1] == 12
            meta = json.loads(g.attrs["ep_meta"])
            assert meta["case"]["case_id"] == case.case_id and meta["instruction"].startswith("Open the")
            assert g.attrs["model_file"].startswith("<mujoco")
            assert g["obs/robot0_agentview_left_segmentation"].shape == (1, 128, 128)
            assert replay_demo(drawer_env, g)
    import clo.demos.hdf5 as hdf5

    def no_rerecording(*a, **k):
        raise AssertionError("a valid demo was recorded again")
    monkeypatch.setattr(hdf5, "record_episode", no_rerecording)
    record_demos(drawer_env, cases, path)  # resumable: valid demos are kept, not re-recorded
    with h5py.File(path, "r") as f:
        assert len(f["data"]) == 2


def test_expert_grasps_again_after_a_stalled_attempt(drawer_env):
    """Dev Train 25: a wide drawer with a recessed pull, 0.74 m high, close beside the robot.
    The first attempt at the pocket's middle stalls (the forearm on the worktop's front edge);
    the expert lifts and hooks the pocket's end away from the robot (RETRY_PLAN), which opens it."""
    env = drawer_env
    env.reset_to_case(make_case("OpenDrawer", "train", 25))
    assert env.drawer.handle == "recessed"
    expert = make_expert(env)
    assert any(env.step_action(expert.act()) for _ in range(get_task(env.task_name).horizon))
    assert expert._retries >= 1 and abs(expert._along[0]) == pytest.approx(env.drawer.hook_slack)


@pytest.mark.parametrize("handle", HANDLE_TYPES)
def test_drawer_handles_compile_with_a_grasp_site_in_front_of_the_face(handle):
    spec = fx.DrawerCabinetSpec("drawer", 0.0, handle=handle)
    root = ET.Element("mujoco")
    ET.SubElement(root, "worldbody").append(fx.drawer_cabinet(spec))
    m = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    names = {m.geom(i).name for i in range(m.ngeom)}
    assert {"bar": {"drawer_handle_bar"}, "recessed": {"drawer_handle_lip", "drawer_handle_floor"},
            "knob": {"drawer_handle_neck", "drawer_handle_knob"}}[handle] <= names
    site = d.site(spec.handle_site).xpos
    assert -0.09 < site[1] < -spec.thickness and spec.drawer_bottom < site[2] < spec.drawer_top
    assert spec.pinch is (handle == "knob")
