"""Microwave tasks: success predicates, the turned_on latch, experts, demos with latches, replay."""
import json

import h5py
import numpy as np
import pytest

import clo.demos.experts as experts
from clo.demos.experts_microwave import MICROWAVE_EXPERTS
from clo.demos.hdf5 import record_demos, replay_demo
from clo.sim import microwave as mw
from clo.sim.cases import make_case, make_cases
from clo.sim.registry import get_task
from clo.sim.spec import neutral_action
from clo.sim.tasks.microwave_tasks import (FIXTURE_VARIANTS, OPEN_TH, STACK_ROBOT_BACK, OpenMicrowave, TurnOffMicrowave,
                                           TurnOnMicrowave, door_open_fraction, is_open, next_latch,
                                           open_success, turn_off_success, turn_on_success)
from clo.sim.tasks.predicates import BUTTON_FAR_TH, joint_norm

TASKS = {"TurnOnMicrowave": TurnOnMicrowave, "TurnOffMicrowave": TurnOffMicrowave,
         "OpenMicrowave": OpenMicrowave}


@pytest.fixture(scope="module")
def envs():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = TASKS[name](make_case(name, "train", 0))
        return cache[name]
    return get


@pytest.fixture
def with_experts(monkeypatch):
    monkeypatch.setattr(experts, "EXPERTS", {**experts.EXPERTS, **MICROWAVE_EXPERTS})


# ---------------------------------------------------------------- pure predicates
def test_door_fraction_uses_robocasa_normalisation():
    assert door_open_fraction(0.0) == pytest.approx(0.0)
    assert door_open_fraction(-np.pi / 2) == pytest.approx(1.0)
    assert door_open_fraction(-np.pi / 4) == pytest.approx(0.5)
    assert joint_norm(0.25, 0.0, 1.0) == pytest.approx(0.25)  # qmin >= 0: no flip
    assert not is_open(-0.89 * np.pi / 2) and is_open(-0.91 * np.pi / 2)
    assert not open_success(0.89) and open_success(0.91) and OPEN_TH == 0.90


def test_press_success_predicates_at_the_distance_threshold():
    assert BUTTON_FAR_TH == 0.15
    assert not turn_on_success(True, 0.14) and turn_on_success(True, 0.16)
    assert not turn_on_success(False, 0.16)
    assert not turn_off_success(False, 0.14) and turn_off_success(False, 0.16)
    assert not turn_off_success(True, 0.16)


def test_latch_rule_follows_robocasa():
    # (turned_on, start, stop, door) -> next
    assert next_latch(False, True, False, 0.0) is True
    assert next_latch(True, False, True, 0.0) is False
    assert next_latch(True, True, True, 0.0) is False     # on: stop wins
    assert next_latch(False, True, True, 0.0) is True     # off: start wins
    assert next_latch(True, False, False, 0.5) is True    # latched
    assert next_latch(False, False, False, 0.5) is False
    assert next_latch(True, False, False, 0.91) is False  # door open >= 90% turns it off
    assert next_latch(False, True, False, 0.91) is False  # and it cannot be started open
    assert next_latch(True, False, False, 0.89) is True


@pytest.mark.parametrize("handle", mw.HANDLE_TYPES)
def test_every_hinge_and_handle_builds_and_swings_towards_the_robot(handle):
    for hinge in ("left", "right"):
        spec = mw.MicrowaveSpec(hinge=hinge, handle=handle)
        body = mw.microwave(spec)
        joint = body.find(f".//joint[@name='{spec.joint_name}']")
        assert joint.get("range") == "-1.5708 0"
        names = [g.get("name") for g in body.iter("geom")]
        assert len(names) == len(set(names))
        assert {spec.start_button, spec.stop_button, spec.tray, f"{spec.name}_door_handle"} <= set(names)
        assert all(g.get("group") in ("1", "5") for g in body.iter("geom"))
        # the buttons stand at least as far out as the door's front face
        assert 2 * spec.button_size[1] >= spec.door_depth
        # the handle site, rotated about the joint axis by q = -pi/2, ends up in front (y < 0)
        site = np.array([float(v) for v in body.find(f".//site[@name='{spec.handle_site}']").get("pos").split()])
        axis = np.array([float(v) for v in joint.get("axis").split()])
        phi = axis[2] * -np.pi / 2
        x, y = site[0], site[1]
        y_open = np.sin(phi) * x + np.cos(phi) * y
        assert y_open < -0.1, (hinge, handle, y_open)


def test_handles_leave_room_for_the_fingers():
    """A recess is a real pocket (closed fingertips fit in it), a knob's neck is long enough for
    open fingers to straddle it behind the disc."""
    r = mw.RECESS
    assert r["depth"] >= 0.028 and 2 * r["half_width"] >= 0.06 and r["drop"] >= 0.04
    spec = mw.MicrowaveSpec(handle="recess")
    assert spec.door_depth == pytest.approx(r["back"] + r["depth"] + r["skin"])
    (neck_r, neck_len), (disc_r, _) = mw.KNOB_NECK, mw.KNOB_DISC
    assert neck_len >= 0.05 and disc_r >= 2.5 * neck_r
    with pytest.raises(ValueError):
        _ = mw.MicrowaveSpec(handle="lever").door_depth


def test_variants_are_recorded_and_all_drawn():
    seen = {k: set() for k in ("fixture_variant", "hinge_side", "handle_type")}
    for i in range(30):
        lay = TurnOnMicrowave.layout_for(make_case("TurnOnMicrowave", "train", i))
        var = lay.meta["variation"]
        for k in seen:
            seen[k].add(var[k])
        assert var["hinge_side"] == lay.meta["microwave_hinge"] and var["handle_type"] == lay.meta["microwave_handle"]
        stacked = var["fixture_variant"] != "counter"
        assert ("micro_housing" in lay.fixture_classes) == stacked
        z = lay.meta["microwave_z"]
        assert 1.20 <= z <= 1.27 if var["fixture_variant"] == "stack_oven" else z <= 1.0
    assert seen == {"fixture_variant": set(FIXTURE_VARIANTS), "hinge_side": {"left", "right"},
                    "handle_type": set(mw.HANDLE_TYPES)}


# ---------------------------------------------------------------- env: success and latch
def test_open_success_by_joint_value(envs):
    env = envs("OpenMicrowave")
    env.reset_to_case(make_case("OpenMicrowave", "val", 0))
    assert env.door_fraction() == pytest.approx(0.0, abs=1e-3) and not env.check_success()
    for frac, expected in ((0.89, False), (0.91, True), (1.0, True), (0.0, False)):
        env.set_joint_qpos(env.microwave.joint_name, -frac * np.pi / 2)
        assert env.door_fraction() == pytest.approx(frac)
        assert env.check_success() is expected
    assert get_task(env.task_name).horizon == 600 and env.instruction() == "Open the microwave door."


def test_initial_state_of_each_task(envs):
    for name, latch, horizon, text in (
            ("TurnOnMicrowave", False, 450, "Press the start button on the microwave."),
            ("TurnOffMicrowave", True, 300, "Press the stop button on the microwave."),
            ("OpenMicrowave", False, 600, "Open the microwave door.")):
        env = envs(name)
        env.reset_to_case(make_case(name, "val", 1))
        assert env.latch_state() == {"turned_on": latch}
        assert env.door_fraction() < 0.005 and not env.check_success()
        assert get_task(env.task_name).horizon == horizon and env.instruction() == text
        meta = env.ep_meta
        assert meta["fixture_refs"] == {"microwave": "microwave"}
        assert meta["microwave_hinge"] == meta["variation"]["hinge_side"]
        # object on its container, inside the microwave tray region (partial check: body centre)
        centre, half = env.microwave.tray_box
        centre = env.microwave.world(centre)
        for obj in (meta["obj"], meta["container"]):
            p = env.obj_pos(obj)
            assert np.all(np.abs(p - centre) <= half + 0.05), (obj, p, centre, half)
        # robot 0.20 m out from the counter front (base footprint reaches 0.15 m ahead of its origin),
        # STACK_ROBOT_BACK more before a stack
        rx, ry = env.body_pos("robot0_base")[:2]
        back = 0.0 if meta["variation"]["fixture_variant"] == "counter" else STACK_ROBOT_BACK
        assert -0.40 - back <= ry <= -0.30 - back and abs(rx - meta["microwave_x"]) <= 0.15


def test_env_success_reads_latch_and_distance(envs):
    env = envs("TurnOnMicrowave")
    env.reset_to_case(make_case("TurnOnMicrowave", "val", 2))
    assert env.eef_button_dist("start") > BUTTON_FAR_TH
    env.set_latch_state({"turned_on": True})
    assert env.check_success()
    env.set_latch_state({"turned_on": False})
    assert not env.check_success()
    off = envs("TurnOffMicrowave")
    off.reset_to_case(make_case("TurnOffMicrowave", "val", 2))
    assert not off.check_success()
    off.set_latch_state({"turned_on": False})
    assert off.check_success()


@pytest.mark.parametrize("name,button,after", [("TurnOnMicrowave", "start", True),
                                                ("TurnOffMicrowave", "stop", False)])
def test_latch_flips_when_the_gripper_touches_the_button(envs, name, button, after):
    env = envs(name)
    env.reset_to_case(make_case(name, "val", 3))
    expert = MICROWAVE_EXPERTS[name](env)
    flipped_at, touched = None, False
    for step in range(get_task(env.task_name).horizon):
        env.step_action(expert.act())
        start, stop = env.button_contacts()
        touched |= (start if button == "start" else stop)
        if env.turned_on == after:
            flipped_at = step
            break
    assert flipped_at is not None and touched, "the latch never flipped"
    assert env.eef_button_dist(button) < BUTTON_FAR_TH and not env.check_success()
    for _ in range(60):  # retreat: the latch stays, success once the gripper is far
        if env.step_action(expert.act()):
            break
    assert env.turned_on == after and env.check_success()


def test_open_door_turns_the_microwave_off(envs):
    env = envs("TurnOffMicrowave")
    env.reset_to_case(make_case("TurnOffMicrowave", "val", 4))
    assert env.turned_on
    env.set_joint_qpos(env.microwave.joint_name, -0.89 * np.pi / 2)
    env.step_action(neutral_action())
    assert env.turned_on
    env.set_joint_qpos(env.microwave.joint_name, -0.95 * np.pi / 2)
    env.step_action(neutral_action())
    assert not env.turned_on and env.door_fraction() >= 0.9


def test_same_seed_same_initial_state_different_seeds_differ(envs):
    env = envs("TurnOnMicrowave")
    states, metas = [], []
    for idx in (5, 5, 6):
        env.reset_to_case(make_case("TurnOnMicrowave", "train", idx))
        states.append(np.array(env.sim.get_state().flatten()))
        metas.append(json.dumps(env.ep_meta, sort_keys=True, default=float))
    assert np.allclose(states[0], states[1]) and metas[0] == metas[1]
    assert metas[0] != metas[2]
    assert states[0].shape != states[2].shape or not np.allclose(states[0], states[2])


def test_demo_stores_the_latch_and_replays_to_success(envs, tmp_path, with_experts):
    env = envs("TurnOffMicrowave")
    path = tmp_path / "demos.hdf5"
    cases = make_cases("TurnOffMicrowave", "train", 1)
    record_demos(env, cases, path)
    with h5py.File(path, "r") as f:
        g = f["data/demo_0"]
        latches = [json.loads(x) for x in g["latches"][()]]
        assert len(latches) == len(g["actions"]) == len(g["states"])
        assert latches[0] == {"turned_on": True}
        assert any(not x["turned_on"] for x in latches)  # pressed before the retreat ended
        meta = json.loads(g.attrs["ep_meta"])
        assert meta["instruction"] == "Press the stop button on the microwave."
        assert replay_demo(env, g)
        assert env.latch_state() == {"turned_on": False}
        # restore() puts the stored step-0 latch back, whatever the env held before
        env.set_latch_state({"turned_on": False})
        env.restore(g.attrs["model_file"], g["states"][0], make_cases("TurnOffMicrowave", "train", 1)[0],
                    latches[0])
        assert env.latch_state() == {"turned_on": True}


# ---------------------------------------------------------------- slow: expert on fresh cases
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TASKS))
def test_expert_succeeds_on_fresh_cases(envs, name):
    """>= 90% on 20 dev Train cases the experts were not tuned on, with every variant drawn."""
    env, wins, seen = envs(name), 0, set()
    for i in range(20, 40):
        env.reset_to_case(make_case(name, "train", i))
        seen |= {v for k, v in env.layout.meta["variation"].items()
                 if k in ("fixture_variant", "hinge_side", "handle_type")}
        expert = MICROWAVE_EXPERTS[name](env)
        wins += any(env.step_action(expert.act()) for _ in range(get_task(env.task_name).horizon))
    assert seen == {*FIXTURE_VARIANTS, "left", "right", *mw.HANDLE_TYPES}
    assert wins >= 18, f"{name}: expert succeeded on {wins}/20"


def test_episode_record_keeps_the_latch(tmp_path):
    """The latch is not MuJoCo state: an episode's record stores it at the start and the end."""
    import json
    from types import SimpleNamespace

    from clo.method.feedback import write_episodes
    from clo.obs.schema import interface_dict
    from clo.runtime.package import run_package_episode
    from clo.runtime.sandbox import SandboxConfig

    policy = tmp_path / "policy"
    policy.mkdir()
    (policy / "policy.py").write_text(
        "import numpy as np\nclass Policy:\n    def __init__(self, i): pass\n    def reset(self, obs): pass\n"
        "    def act(self, obs):\n        a = np.zeros(12); a[11] = -1; return a\n")
    case = make_case("TurnOffMicrowave", "val", 0)
    env = TASKS["TurnOffMicrowave"](case)
    obs = SimpleNamespace(option="full", height=64, width=64, shadows=False, reflections=False)
    r = run_package_episode(env, case, policy, interface_dict("full", "TurnOffMicrowave", "", 5, 64, 64), obs,
                    SandboxConfig(), tmp_path / "scratch", 5)
    assert r.latches == {"start": {"turned_on": True}, "end": {"turned_on": True}}
    write_episodes(tmp_path / "episodes.json", [r])
    assert json.loads((tmp_path / "episodes.json").read_text())[0]["latches"]["start"] == {"turned_on": True}
