"""Stove and coffee-machine tasks: success predicates, knobs and flames, the coffee latch,
seeding, experts, demos with latches, replay."""
import json

import h5py
import numpy as np
import pytest

import clo.demos.experts as experts
from clo.demos.experts_stove_coffee import STOVE_COFFEE_EXPERTS
from clo.demos.hdf5 import record_demos, replay_demo
from clo.sim import coffee as cf
from clo.sim import stove as st
from clo.sim.cases import make_case, make_cases
from clo.sim.registry import get_task
from clo.sim.tasks.predicates import BUTTON_FAR_TH, GRIPPER_FAR
from clo.sim.tasks.stove_coffee_tasks import (KNOB_ON_MIN, MUG_XY_TH, MUG_Z_TH, CoffeeSetupMug, StartCoffeeMachine, TurnOnStove,
                                              coffee_setup_mug_success, knob_on, mug_under_dispenser,
                                              next_coffee_latch, start_coffee_success, stove_on_success)

TASKS = {"TurnOnStove": TurnOnStove, "CoffeeSetupMug": CoffeeSetupMug, "StartCoffeeMachine": StartCoffeeMachine}
TWO_PI = 2 * np.pi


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
    monkeypatch.setattr(experts, "EXPERTS", {**experts.EXPERTS, **STOVE_COFFEE_EXPERTS})


# ---------------------------------------------------------------- pure predicates
def test_knob_on_threshold_both_sides_and_near_two_pi():
    assert KNOB_ON_MIN == 0.35
    assert not knob_on(0.0) and not knob_on(0.34) and knob_on(0.36)
    assert knob_on(np.pi) and knob_on(TWO_PI - 0.36) and not knob_on(TWO_PI - 0.34)
    assert not knob_on(TWO_PI) and not knob_on(TWO_PI + 0.34) and knob_on(TWO_PI + 0.36)
    # negative angles: q mod 2pi wraps them near 2pi
    assert knob_on(-0.36) and not knob_on(-0.34)
    assert stove_on_success(0.36) and not stove_on_success(0.34)
    assert st.flame_alpha(0.36) > 0 and st.flame_alpha(0.34) == 0.0


def test_mug_predicates_at_the_thresholds():
    assert (MUG_XY_TH, MUG_Z_TH, GRIPPER_FAR) == (0.04, 0.10, 0.25)
    site = np.array([0.2, 0.3, 0.94])
    far_eef = site + np.array([0.0, -0.40, 0.20])
    assert mug_under_dispenser(site + [0.03, 0.0, 0.045], site)
    assert not mug_under_dispenser(site + [0.05, 0.0, 0.045], site)
    assert mug_under_dispenser(site + [0.0, 0.0, 0.09], site) and not mug_under_dispenser(site + [0, 0, 0.11], site)
    assert coffee_setup_mug_success(site + [0.03, 0.0, 0.045], site, far_eef)
    assert not coffee_setup_mug_success(site + [0.05, 0.0, 0.045], site, far_eef)
    mug = site + [0.0, 0.0, 0.045]
    assert not coffee_setup_mug_success(mug, site, mug + [0.0, -0.24, 0.0])  # gripper too close
    assert coffee_setup_mug_success(mug, site, mug + [0.0, -0.26, 0.0])


def test_coffee_latch_rule_and_success_at_the_distance_threshold():
    assert BUTTON_FAR_TH == 0.15
    assert next_coffee_latch(False, True) is True
    assert next_coffee_latch(True, False) is True      # stays on
    assert next_coffee_latch(False, False) is False
    assert not start_coffee_success(True, [0.14]) and start_coffee_success(True, [0.16])
    assert not start_coffee_success(False, [0.16])
    assert not start_coffee_success(True, [0.16, 0.14])  # every button must be far


# ---------------------------------------------------------------- envs: layout, knobs, flames
def test_stove_names_instruction_and_initial_state(envs):
    env = envs("TurnOnStove")
    knobs, pans = set(), set()
    for i in range(8):
        env.reset_to_case(make_case("TurnOnStove", "val", i))
        m = env.layout.meta
        knobs.add(m["knob"])
        pans.add(m["cookware_on_target"])
        assert m["knob"] in env.stove.burners and env.stove.burners in st.BURNER_SETS.values()
        assert env.instruction() == f"Turn on the {m['knob'].replace('_', ' ')} burner of the stove."
        assert env.knob_q() == pytest.approx(0.0, abs=1e-3) and not env.check_success()
        for loc in env.stove.burners:
            for name in (env.stove.flame_site(loc), env.stove.place_site(loc)):
                env.sim.model.site_name2id(name)
            env.sim.model.joint_name2id(f"stove_knob_{loc}_joint")
        assert 1 <= sum(o.name.startswith("distr_counter") for o in env.layout.objects) <= 3
    assert len(knobs) > 2 and pans == {True, False}
    assert get_task(env.task_name).horizon == 450


def _variants(cls, n=40):
    name = cls.task_name
    return {cls.layout_for(c).meta["variation"]["fixture_variant"] for c in make_cases(name, "train", n)}


def test_fixture_variants_are_drawn_and_recorded():
    assert _variants(TurnOnStove) == {f"{n}_burner_{p}_knobs" for n in st.BURNER_SETS for p in st.KNOB_PANELS}
    for cls in (CoffeeSetupMug, StartCoffeeMachine):
        assert _variants(cls) == {f"{m}_{p}_button" for m in cf.COFFEE_MODELS for p in cf.BUTTON_PLACES}


@pytest.mark.parametrize("panel", st.KNOB_PANELS)
def test_knob_panels_axes_and_order(envs, panel):
    """Front knobs turn about -y (out of the face), top knobs about z; either row runs left to
    right in knob_order, one knob per burner, within the cooktop's width."""
    env = envs("TurnOnStove")
    case = next(c for c in make_cases("TurnOnStove", "train", 40)
                if TurnOnStove.layout_for(c).meta["knob_panel"] == panel)
    env.reset_to_case(case)
    s, m = env.stove, env.sim.model
    xs = [env.site_pos(s.knob_site(loc))[0] for loc in s.knob_order]
    assert sorted(s.knob_order) == sorted(s.burners) and xs == sorted(xs)
    assert s.x - s.width / 2 < xs[0] and xs[-1] < s.x + s.width / 2
    axis = env.to_task(env.sim.data.xaxis[m.joint_name2id(s.joint_name(env.knob))])
    assert np.allclose(axis, [0, 0, 1] if panel == "top" else [0, -1, 0], atol=1e-6)
    knob = env.site_pos(s.knob_site(env.knob))
    assert knob[2] > s.top_z if panel == "top" else (knob[1] < 0 and knob[2] < s.height)


def test_coffee_button_placements(envs):
    env = envs("StartCoffeeMachine")
    for place in cf.BUTTON_PLACES:
        case = next(c for c in make_cases("StartCoffeeMachine", "train", 40)
                    if StartCoffeeMachine.layout_for(c).meta["button_place"] == place)
        env.reset_to_case(case)
        s = env.coffee_machine
        btn = env.geom_pos(s.start_button)
        top_z = s.z + s.height
        if place == "top":
            assert btn[2] > top_z and btn[1] > s.y + s.head_front
        else:
            assert btn[2] < top_z and btn[1] < s.y + s.head_front


def test_stove_success_and_flame_follow_the_target_knob(envs):
    env = envs("TurnOnStove")
    env.reset_to_case(make_case("TurnOnStove", "val", 0))
    joint, flame = env.stove.joint_name(env.knob), env.stove.flame_site(env.knob)
    sid = env.sim.model.site_name2id(flame)
    for q, expected in ((0.34, False), (0.36, True), (TWO_PI - 0.34, False), (TWO_PI - 0.36, True),
                        (-0.36, True), (0.0, False)):
        env.set_joint_qpos(joint, q)
        env.update_latches()
        assert env.check_success() is expected, q
        assert bool(env.sim.model.site_rgba[sid][3] > 0) is expected


def test_knob_stays_where_it_is_turned(envs):
    env = envs("TurnOnStove")
    env.reset_to_case(make_case("TurnOnStove", "val", 1))
    env.set_joint_qpos(env.stove.joint_name(env.knob), 0.8)
    from clo.sim.spec import neutral_action
    for _ in range(20):
        env.step_action(neutral_action())
    assert env.knob_q() == pytest.approx(0.8, abs=0.02)


@pytest.mark.parametrize("name", sorted(TASKS))
def test_same_seed_same_initial_state_different_seeds_differ(envs, name):
    env = envs(name)
    states = []
    for i in (3, 3, 4):
        env.reset_to_case(make_case(name, "train", i))
        states.append(np.array(env.sim.get_state().flatten()))
    assert np.allclose(states[0], states[1])
    assert states[0].shape != states[2].shape or not np.allclose(states[0], states[2])


def test_mug_has_a_handle_and_sits_near_the_machine(envs):
    env = envs("CoffeeSetupMug")
    sides = set()
    for i in range(6):
        env.reset_to_case(make_case("CoffeeSetupMug", "val", i))
        m = env.sim.model
        m.geom_name2id("obj_mug_body"), m.geom_name2id("obj_mug_handle")
        mug, _ = env.mug_pos(), env.receptacle_pos()  # both resolve on every case
        spec = env.coffee_machine
        sides.add(env.layout.meta["mug_side"])
        assert spec.width / 2 < abs(mug[0] - spec.x) < spec.width / 2 + 0.30
        assert 0.0 < mug[1] < 0.40 and not env.check_success()
        yaw = env.layout.objects[0].yaw
        assert np.pi / 4 <= yaw <= np.pi / 2
        m.site_name2id("coffee_machine_receptacle_place_site"), m.geom_name2id("coffee_machine_start_button")
    assert sides == {"left", "right"}
    assert env.instruction() == "Pick the mug from the counter and place it under the coffee machine dispenser."
    assert get_task(env.task_name).horizon == 600


def test_start_coffee_latch_flips_on_button_contact_and_success_needs_distance(envs, monkeypatch):
    env = envs("StartCoffeeMachine")
    env.reset_to_case(make_case("StartCoffeeMachine", "val", 0))
    assert env.latch_state() == {"turned_on": False} and not env.check_success()
    assert mug_under_dispenser(env.mug_pos(), env.receptacle_pos())
    expert = STOVE_COFFEE_EXPERTS["StartCoffeeMachine"](env)
    touched = False
    for _ in range(120):
        before = env.turned_on
        env.step_action(expert.act())
        if not before and env.turned_on:
            touched = env.button_pressed()  # flipped in the step where the gripper touches it
            break
    assert env.turned_on and touched
    assert env.latch_state() == {"turned_on": True}
    btn = env.geom_pos(env.coffee_machine.start_button)
    monkeypatch.setattr(env, "eef_pos", lambda: btn + np.array([0.0, -0.14, 0.0]))
    assert not env.check_success()
    monkeypatch.setattr(env, "eef_pos", lambda: btn + np.array([0.0, -0.16, 0.0]))
    assert env.check_success()
    env.set_latch_state({"turned_on": False})
    assert not env.check_success()
    assert env.instruction() == "Press the button on the coffee machine to serve coffee."


def test_start_coffee_demo_stores_the_latch_and_replays(envs, tmp_path, with_experts):
    env = envs("StartCoffeeMachine")
    path = tmp_path / "demos.hdf5"
    case = make_cases("StartCoffeeMachine", "train", 1)[0]
    record_demos(env, [case], path)
    with h5py.File(path, "r") as f:
        g = f["data/demo_0"]
        latches = [json.loads(x) for x in g["latches"][()]]
        assert len(latches) == len(g["actions"]) == len(g["states"])
        assert latches[0] == {"turned_on": False} and latches[-1] == {"turned_on": True}
        assert replay_demo(env, g)
        assert env.latch_state() == {"turned_on": True}
        # restoring a mid-episode state brings its stored latch back, and the rest of the demo succeeds
        k = next(i for i, x in enumerate(latches) if x["turned_on"])
        env.restore(g.attrs["model_file"], g["states"][k], case, latches[k])
        assert env.latch_state() == {"turned_on": True}
        env.restore(g.attrs["model_file"], g["states"][0], case, latches[0])
        assert env.latch_state() == {"turned_on": False}


# ---------------------------------------------------------------- slow: experts and demos
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TASKS))
def test_expert_succeeds_on_fresh_cases(envs, name):
    """>= 90% on dev Train 20-39; the draw covers the knob panels / button placements and sizes."""
    env, wins, variants = envs(name), 0, set()
    for i in range(20, 40):
        env.reset_to_case(make_case(name, "train", i))
        variants.add(env.layout.meta["variation"]["fixture_variant"])
        expert = STOVE_COFFEE_EXPERTS[name](env)
        wins += any(env.step_action(expert.act()) for _ in range(get_task(env.task_name).horizon))
    assert wins >= 18, f"{name}: expert succeeded on {wins}/20"
    parts = {p for v in variants for p in v.split("_")}
    assert parts >= ({"front", "top"} | ({"4", "5", "6"} if name == "TurnOnStove" else set(cf.COFFEE_MODELS)))


@pytest.mark.slow
@pytest.mark.parametrize("name,variant", [("TurnOnStove", "front_knobs"), ("TurnOnStove", "top_knobs"),
                                          ("CoffeeSetupMug", "front_button"), ("StartCoffeeMachine", "top_button")])
def test_demo_replays_to_success(envs, name, variant, tmp_path, with_experts):
    """Both stove experts (push, twist) and the top-button press replay state by state."""
    env, cls = envs(name), TASKS[name]
    case = next(c for c in make_cases(name, "train", 40)
                if cls.layout_for(c).meta["variation"]["fixture_variant"].endswith(variant))
    path = tmp_path / "demos.hdf5"
    record_demos(env, [case], path)
    with h5py.File(path, "r") as f:
        g = f["data/demo_0"]
        meta = json.loads(g.attrs["ep_meta"])
        assert meta["instruction"] == env.instruction()
        assert replay_demo(env, g)
