"""Sink tasks: success predicates on both sides of their thresholds, seeded cases, experts, demos."""
import json

import h5py
import numpy as np
import pytest

from clo.sim.cases import make_case, make_cases
from clo.sim import sink as sk
from clo.sim.registry import get_task
from clo.sim.tasks import sink_tasks as st
from clo.sim.tasks.predicates import gripper_obj_far

TASKS = ["TurnOffSinkFaucet", "TurnOnSinkFaucet", "PickPlaceCounterToSink", "PickPlaceSinkToCounter"]
HORIZONS = {"TurnOffSinkFaucet": 300, "TurnOnSinkFaucet": 600, "PickPlaceCounterToSink": 600,
            "PickPlaceSinkToCounter": 900}
_ENVS: dict = {}


def get_env(task):
    if task not in _ENVS:
        _ENVS[task] = getattr(st, task)(make_case(task, "train", 0))
    return _ENVS[task]


def set_obj_pose(env, name, pos, yaw=0.0):
    """Put a layout object at a task-frame pose, at rest."""
    env.set_obj_pose(name, pos, yaw, forward=False)
    env.sim.data.qvel[:] = 0.0
    env.sim.forward()


# ------------------------------------------------------------------ pure predicates
def test_water_on_threshold():
    assert not st.water_on(0.0)
    assert not st.water_on(0.39)
    assert not st.water_on(0.40)
    assert st.water_on(0.41)
    assert st.water_on(0.52)
    assert st.water_on(2 * np.pi + 0.45)  # q mod 2pi
    assert not st.water_on(-0.1)           # -0.1 mod 2pi = 6.18 > pi
    assert not st.water_on(np.pi + 0.01)


def test_region_far_and_receptacle_predicates():
    lo, hi = [0.0, 0.0, 0.75], [0.5, 0.3, 0.93]
    assert st.point_in_region([0.25, 0.15, 0.80], lo, hi)
    assert not st.point_in_region([0.25, 0.15, 0.93 + 0.2], lo, hi)
    assert not st.point_in_region([0.52, 0.15, 0.80], lo, hi)
    assert st.point_in_region([0.52, 0.15, 0.80], lo, hi, th=0.05)
    assert gripper_obj_far([0, 0, 1.1], [0, 0, 0.84])
    assert not gripper_obj_far([0, 0, 1.0], [0, 0, 0.84])
    assert st.counter_to_sink_success([0.25, 0.15, 0.8], [0.25, 0.15, 1.2], lo, hi)
    assert not st.counter_to_sink_success([0.25, 0.15, 0.8], [0.25, 0.15, 0.9], lo, hi)  # gripper near
    assert not st.counter_to_sink_success([0.25, 0.15, 1.13], [0.25, 0.15, 1.5], lo, hi)  # held above
    assert st.obj_in_receptacle(True, [0.0, 0.069, 1.0], [0, 0, 0.95], 0.1)
    assert not st.obj_in_receptacle(True, [0.0, 0.071, 1.0], [0, 0, 0.95], 0.1)
    assert not st.obj_in_receptacle(False, [0.0, 0.0, 1.0], [0, 0, 0.95], 0.1)
    assert st.sink_to_counter_success(True, [0, 0, 1.0], [0, 0, 0.95], 0.1, True, [0, 0, 1.3])
    assert not st.sink_to_counter_success(True, [0, 0, 1.0], [0, 0, 0.95], 0.1, False, [0, 0, 1.3])
    assert not st.sink_to_counter_success(True, [0, 0, 1.0], [0, 0, 0.95], 0.1, True, [0, 0, 1.1])


# ------------------------------------------------------------------ predicates in the scene
@pytest.mark.parametrize("task", ["TurnOffSinkFaucet", "TurnOnSinkFaucet"])
def test_faucet_success_by_joint_value(task):
    env = get_env(task)
    env.reset_to_case(make_case(task, "val", 0))
    assert not env.check_success()  # the task is not solved at step 0
    site = env.sim.model.site_name2id(env.sink.water_site)
    for q, on in ((0.39, False), (0.41, True), (0.0, False), (0.50, True)):
        env.set_joint_qpos(env.sink.handle_joint, q)
        assert env.water_on() is on
        assert env.check_success() is (on if task == "TurnOnSinkFaucet" else not on)
        assert env.sim.model.site_rgba[site][3] == (1.0 if on else 0.0)
    jid = env.sim.model.joint_name2id
    assert tuple(env.sim.model.jnt_range[jid(env.sink.handle_joint)]) == pytest.approx((0.0, 0.52))
    assert tuple(env.sim.model.jnt_range[jid(env.sink.temp_joint)]) == pytest.approx((-0.785, 0.785))
    assert tuple(env.sim.model.jnt_range[jid(env.sink.spout_joint)]) == pytest.approx((-1.57, 1.57))
    assert get_task(env.task_name).horizon == HORIZONS[task]


def _case_with(task, key, value, n=40):
    """The first dev Train case whose variation record has ``key == value``."""
    cls = getattr(st, task)
    return next(c for c in make_cases(task, "train", n) if cls.layout_for(c).meta["variation"][key] == value)


def test_faucet_handle_types_are_drawn_and_recorded():
    for task in ("TurnOnSinkFaucet", "PickPlaceCounterToSink"):
        cls = getattr(st, task)
        seen = {cls.layout_for(c).meta["variation"]["handle_type"] for c in make_cases(task, "train", 30)}
        assert seen == set(sk.HANDLE_TYPES), task
    lay = st.TurnOnSinkFaucet.layout_for(make_case("TurnOnSinkFaucet", "train", 0))
    v = lay.meta["variation"]
    assert v["fixture_variant"] == f"{v['handle_type']}_faucet" and lay.meta["handle_type"] == v["handle_type"]


@pytest.mark.parametrize("handle", sk.HANDLE_TYPES)
def test_faucet_handle_joints_and_water_by_handle_type(handle):
    """Both handle types keep RoboCasa's joint names and ranges; a knob turns about z, and its
    cap has a neck below it (the fingertips fit under the cap's rim)."""
    task = "TurnOnSinkFaucet"
    env = get_env(task)
    env.reset_to_case(_case_with(task, "handle_type", handle))
    m, s = env.sim.model, env.sink
    assert s.handle_type == handle and not env.water_on()
    jid = m.joint_name2id(s.handle_joint)
    assert tuple(m.jnt_range[jid]) == pytest.approx(sk.HANDLE_RANGE)
    assert tuple(m.jnt_range[m.joint_name2id(s.temp_joint)]) == pytest.approx(sk.TEMP_RANGE)
    axis = env.to_task(env.sim.data.xaxis[jid])
    assert np.allclose(np.abs(axis), [0, 0, 1] if handle == "knob" else [0, 1, 0], atol=1e-6)
    for q, on in ((0.39, False), (0.45, True)):
        env.set_joint_qpos(s.handle_joint, q)
        assert env.water_on() is on and env.check_success() is on
    if handle == "knob":
        knob = env.site_pos(s.knob_site)
        assert knob[2] - s.top_z == pytest.approx(s.cap_z) and s.knob_neck >= 0.04
        assert abs(knob[0] - (s.x + s.faucet_x)) >= 0.10  # beside the column, room for the hand


def test_faucet_initial_states():
    off, on = get_env("TurnOffSinkFaucet"), get_env("TurnOnSinkFaucet")
    for i in range(4):
        off.reset_to_case(make_case("TurnOffSinkFaucet", "train", i))
        assert 0.39 < off.handle_q() <= 0.5 and off.water_on()  # holds its value through the settle
        on.reset_to_case(make_case("TurnOnSinkFaucet", "train", i))
        assert abs(on.handle_q()) < 0.01 and not on.water_on()
    assert off.instruction() == "Turn off the sink faucet." and on.instruction() == "Turn on the sink faucet."


def test_counter_to_sink_success_by_object_pose():
    task = "PickPlaceCounterToSink"
    env = get_env(task)
    env.reset_to_case(make_case(task, "val", 0))
    assert not env.check_success()
    lo, hi = (np.array(v) for v in env.sink.basin_region())
    spec = env.layout.objects[env._obj_index("obj")]
    centre = np.array([(lo[0] + hi[0]) / 2, lo[1] + 0.08, env.sink.floor_z + spec.half_height + 0.001])
    set_obj_pose(env, "obj", centre)
    assert np.linalg.norm(env.eef_pos() - centre) > 0.25
    assert env.check_success()
    set_obj_pose(env, "obj", centre + [0, 0, hi[2] - centre[2] + 0.2])  # held 0.2 m above the basin
    assert not env.check_success()
    assert env.instruction() == f"Pick the {spec.category} from the counter and place it in the sink."


def test_sink_to_counter_success_by_object_pose():
    task = "PickPlaceSinkToCounter"
    env = get_env(task)
    env.reset_to_case(make_case(task, "val", 0))
    assert not env.check_success()
    cont = env.layout.objects[env._obj_index("container")]
    spec = env.layout.objects[env._obj_index("obj")]
    c = env.obj_pos("container")
    on_top = c + [0.0, 0.0, cont.half_height + spec.half_height - 0.0005]
    set_obj_pose(env, "obj", on_top)
    assert env.task_state()["obj_on_container"] and env.task_state()["container_on_counter"]
    assert env.check_success()
    set_obj_pose(env, "obj", on_top + [0.0, 0.0, 0.2])  # held above the container
    assert not env.check_success()
    off_centre = on_top + [0.0, 0.75 * cont.size[0], 0.0]  # touching, but beyond 0.7 x radius
    set_obj_pose(env, "obj", off_centre)
    assert not env.check_success()
    m = env.layout.meta
    assert env.instruction() == (f"Pick the {m['obj_category']} from the sink and place it on the "
                                 f"{m['container_category']} located on the counter.")


# ------------------------------------------------------------------ seeded cases
def _initial(env, case):
    env.reset_to_case(case)
    return env.sim.get_state().flatten().copy(), json.loads(json.dumps(env.ep_meta, default=float))


@pytest.mark.parametrize("task", TASKS)
def test_same_seed_same_initial_state(task):
    env = get_env(task)
    s1, m1 = _initial(env, make_case(task, "train", 3))
    _initial(env, make_case(task, "train", 4))
    s2, m2 = _initial(env, make_case(task, "train", 3))
    assert m1 == m2
    assert s1.shape == s2.shape and np.allclose(s1, s2)


@pytest.mark.parametrize("task", TASKS)
def test_different_seeds_differ(task):
    env = get_env(task)
    metas = [_initial(env, c)[1] for c in make_cases(task, "train", 4)]
    for key in ("robot_base_pos", "sink_x", "sink_width", "basin_region"):
        assert len({json.dumps(m[key]) for m in metas}) == 4, key
    if task == "TurnOffSinkFaucet":
        assert len({m["handle_init_q"] for m in metas}) == 4
    if task.startswith("PickPlace"):
        assert len({json.dumps(m["object_cfgs"][0]["pos"]) for m in metas}) == 4
    n_distr = {sum(o["name"].startswith("distr_counter") for o in m["object_cfgs"]) for m in metas}
    assert n_distr <= {1, 2, 3}


@pytest.mark.slow
def test_sides_and_categories_vary():
    env = get_env("PickPlaceCounterToSink")
    sides, cats = set(), set()
    for case in make_cases("PickPlaceCounterToSink", "train", 10):
        env.reset_to_case(case)
        sides.add(env.layout.meta["obj_side"])
        cats.add(env.layout.meta["obj_category"])
        names = [o.name for o in env.layout.objects]
        assert "distr_sink" in names and any(n.startswith("distr_counter") for n in names)
        lo, hi = env.sink.basin_region()
        assert st.point_in_region(env.obj_pos("distr_sink"), lo, hi)
        assert not st.point_in_region(env.obj_pos("obj"), lo, hi, th=0.02)
    assert sides == {"left", "right"} and len(cats) >= 3


# ------------------------------------------------------------------ experts and demos (slow)
@pytest.fixture
def sink_experts(monkeypatch):
    import clo.demos.experts as experts
    from clo.demos.experts_sink import SINK_EXPERTS
    for k, v in SINK_EXPERTS.items():
        monkeypatch.setitem(experts.EXPERTS, k, v)
    return experts


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_expert_succeeds_on_fresh_cases(task, sink_experts):
    """>= 90% on dev Train 20-39 (cases the experts were not tuned on first), both handle types drawn."""
    env, wins, handles = get_env(task), 0, set()
    for i in range(20, 40):
        env.reset_to_case(make_case(task, "train", i))
        handles.add(env.layout.meta["variation"]["handle_type"])
        expert = sink_experts.make_expert(env)
        wins += any(env.step_action(np.clip(expert.act(), -1, 1)) for _ in range(get_task(env.task_name).horizon))
    assert wins >= 18, f"{task}: expert succeeded on {wins}/20"
    assert handles == set(sk.HANDLE_TYPES)


@pytest.mark.slow
@pytest.mark.parametrize("task,handle", [(t, h) for t in TASKS for h in sk.HANDLE_TYPES
                                         if h == "lever" or t.endswith("Faucet")])
def test_recorded_demo_replays_to_success(task, handle, sink_experts, tmp_path):
    from clo.demos.hdf5 import record_demos, replay_demo
    env = get_env(task)
    path = tmp_path / "demos.hdf5"
    cases = [_case_with(task, "handle_type", handle)]
    records = record_demos(env, cases, path)
    assert records[0].success and records[0].steps <= get_task(env.task_name).horizon
    with h5py.File(path, "r") as f:
        g = f["data"]["demo_0"]
        assert len(g["states"]) == len(g["actions"]) == g.attrs["num_samples"]
        meta = json.loads(g.attrs["ep_meta"])
        assert meta["task"] == task and meta["case"]["case_id"] == cases[0].case_id
        assert "basin_region" in meta and "fixture_refs" in meta
        assert replay_demo(env, g)
