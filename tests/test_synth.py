"""The embedded synthesizer's archive reuse, decided from the archive alone (ref=initial4|best4)."""
from __future__ import annotations

import copy
import json

import pytest

from clo.agents.synth import transfer


def phase(name, gripper=-1.0, hold=False, tol=0.01):
    return {"name": name, "target": 0, "offset": [0.0, -0.1, 0.0], "gripper": gripper, "tol": tol, "gain": 1.0,
            "max_speed": 0.5, "max_steps": 60, "hold": hold, "extend": 0.0, "quat": None}


def params_of(*phases, task="T"):
    return {"task": task, "targets": [{"name": "t", "spec": {"mode": "label"}, "search_radius": 0.3}],
            "phases": [copy.deepcopy(p) for p in phases]}


PULL = (phase("approach_handle"), phase("reach_handle"), phase("grasp_handle", 1.0, True),
        phase("retreat_handle", 1.0))
PUSH = (phase("approach_door"), phase("reach_door"), phase("move_door"))


def write_impl(root, name, params):
    """An archived implementation, exported the way a source run exports it."""
    from clo import archive

    package = root.parent / f"{root.name}_packages" / name
    package.mkdir(parents=True)
    (package / "params.json").write_text(json.dumps(params))
    archive.export(root, name, package, {"run_id": "test"})


def test_reuse_takes_all_fixes_from_the_same_structure_and_generic_ones_otherwise(tmp_path):
    arch = tmp_path / "best4"
    write_impl(arch, "OpenDrawer", {**params_of(*PULL), "fixes": ["lower_grasp", "loosen:reach_handle"]})
    write_impl(arch, "TurnOnMicrowave", {**params_of(*PUSH), "fixes": ["lower_grasp", "widen_search"]})
    write_impl(arch, "TurnOffSinkFaucet", params_of(*PUSH))  # a first executable generation: no fixes
    log = []
    new = params_of(*(dict(p, name=p["name"].replace("handle", "knob")) for p in PULL))
    used = transfer.reuse(new, arch, log.append)

    assert used == ["OpenDrawer", "TurnOnMicrowave"]
    assert new["fixes"] == ["OpenDrawer:lower_grasp", "OpenDrawer:loosen:reach_knob", "TurnOnMicrowave:widen_search"]
    assert new["phases"][1]["tol"] == pytest.approx(0.01 * 0.7 * 1.5)          # lower_grasp, then loosen
    assert new["targets"][0]["search_radius"] == pytest.approx(0.39)             # widen_search
    decisions = {d["implementation"]: d for d in log[0]["decisions"]}
    assert decisions["TurnOffSinkFaucet"]["reused"] == [] and "no revisions" in decisions["TurnOffSinkFaucet"]["why"]
    assert decisions["TurnOnMicrowave"]["reused"] == ["widen_search"]             # lower_grasp needs a grasp there


def test_an_archive_without_revisions_changes_nothing(tmp_path):
    arch = tmp_path / "initial4"
    for name in ("OpenDrawer", "TurnOnMicrowave"):
        write_impl(arch, name, params_of(*PULL))
    new = params_of(*PULL)
    before = copy.deepcopy(new)
    assert transfer.reuse(new, arch, lambda _: None) == [] and new == before


@pytest.mark.slow
def test_generated_policy_succeeds_where_no_demo_had_the_drawer(compose, tmp_path):
    """Synthesize from 3 demos, then test on the 2 of 12 Test cases whose handle offset from the
    gripper (in the robot's base frame) is farthest from every demo's, among the cases with the
    demos' handle type (a bar; chosen by distance alone, before any episode runs)."""
    import numpy as np

    from clo.job.runner import run_job
    from clo.obs.schema import interface_dict
    from clo.runtime.evaluator import Evaluator
    from clo.sim.cases import make_cases

    cfg = compose(["task=open_drawer", "split.train=3", "split.val=0", "split.test=0", "budget.generations=1",
                   "runtime.progress=false", "export_archive=false"])
    run_job(cfg, tmp_path / "run", tmp_path)
    ev = Evaluator(cfg.task.name, cfg.task.horizon, cfg.obs, cfg.runtime, tmp_path / "scratch")
    env = ev.env(make_cases("OpenDrawer", "train", 1)[0])

    def handle_offset(case):
        env.reset_to_case(case)
        d = env.sim.data
        world = np.asarray(d.get_site_xpos(env.drawer.handle_site)) - d.get_site_xpos("gripper0_right_grip_site")
        return np.asarray(d.get_body_xmat("robot0_base")).reshape(3, 3).T @ world

    def handle_type(case):
        return env.layout_for(case).meta["variation"]["handle_type"]

    train = make_cases("OpenDrawer", "train", 3)
    assert {handle_type(c) for c in train} >= {"bar"}
    demos = [handle_offset(c) for c in train if handle_type(c) == "bar"]
    bar_tests = [c for c in make_cases("OpenDrawer", "test", 12) if handle_type(c) == "bar"]
    novelty = sorted(((min(np.linalg.norm(handle_offset(c) - d) for d in demos), i, c)
                      for i, c in enumerate(bar_tests)), key=lambda x: -x[0])
    far = [c for _, _, c in novelty[:2]]
    assert novelty[1][0] > 0.1                       # 10+ cm from any demonstrated handle offset
    iface = interface_dict("full", "OpenDrawer", "", cfg.task.horizon, cfg.obs.height, cfg.obs.width)
    results = ev.run(tmp_path / "run" / "generations" / "g01" / "policy", iface, far, "moved")
    ev.close()
    assert [r.success for r in results] == [True, True], [(r.case.case_id, r.steps, r.error) for r in results]


PICK = (phase("approach_obj"), phase("reach_obj"), phase("grasp_obj", 1.0, True), phase("carry_sink", 1.0, tol=0.03),
        phase("release_sink", -1.0, True), phase("retreat_sink"))


def traces_for(labels, widths):
    import numpy as np

    return {"case_0_phase": np.array(labels), "case_0_eef_pos": np.zeros((len(labels), 3)),
            "case_0_gripper_qpos": np.array([[w / 2, -w / 2] for w in widths])}


EPISODE = {"case_id": 0, "success": False, "error": ""}


def test_a_waypoint_beyond_the_demonstrated_reach_is_diagnosed_and_fixed_by_driving():
    from clo.agents.synth.agent import SynthAgent
    from clo.agents.synth.revise import revise

    params = params_of(*PICK)
    params["demo_base"] = {"reach": 0.71, "forward_max": 0.0, "speed": 0.6, "demos_driving": 4}
    # the arm stalls 15 cm short of a grasp waypoint 0.93 m from its base, closes on nothing, goes on
    labels = (["approach_obj [go 0.300 base 0.930]"] * 5 + ["reach_obj [go 0.150 base 0.930]"] * 5
              + ["grasp_obj [go 0.150 base 0.930]"] * 3 + ["carry_sink [go 0.010 base 0.500]"] * 5
              + ["release_sink [go 0.010 base 0.500]"] * 3 + ["retreat_sink [go 0.010 base 0.500]"] * 5)
    traces = traces_for(labels, [0.08] * 10 + [0.0] * 11 + [0.08] * 5)
    assert SynthAgent.diagnose(EPISODE, traces, params) == "out_of_reach"
    changes, fixes, _ = revise(params, ["out_of_reach", "success"], set())
    assert fixes == ["drive_base"] and "0.71 m" in changes[0]
    assert params["drive"] == {"reach": 0.67, "forward_max": 0.0, "speed": 0.6, "max_steps": 150}
    # a waypoint within reach that is missed is not a reach problem: the empty grip is found while
    # the object should be held (between grasp and release), not after the release opened it
    near = [lbl.replace("base 0.930", "base 0.500").replace("go 0.150", "go 0.005") for lbl in labels]
    assert SynthAgent.diagnose(EPISODE, traces_for(near, [0.08] * 10 + [0.0] * 11 + [0.08] * 5), params) \
        == "missed_grasp"
    held = [0.08] * 10 + [0.05] * 11 + [0.08] * 5
    assert SynthAgent.diagnose(EPISODE, traces_for(near, held), params) == "final_reached_not_done"


def test_driving_is_lent_across_phase_structures(tmp_path):
    source = params_of(*PICK)
    source["fixes"] = ["drive_base", "lower_release"]
    write_impl(tmp_path, "PickPlaceCounterToSink", source)
    target = params_of(*PULL)
    target["demo_base"] = {"reach": 0.70, "forward_max": 0.1, "speed": 0.5, "demos_driving": 2}
    assert transfer.reuse(target, tmp_path, lambda _: None) == ["PickPlaceCounterToSink"]
    assert target["fixes"] == ["PickPlaceCounterToSink:drive_base"]
    assert target["drive"]["reach"] == 0.66 and target["drive"]["forward_max"] == 0.1
    # a target whose own demos never drove the base does not take up driving
    still = params_of(*PULL)
    still["demo_base"] = {"reach": 0.54, "forward_max": 0.0, "speed": 0.5, "demos_driving": 0}
    assert transfer.reuse(still, tmp_path, lambda _: None) == []
    assert "drive" not in still


def test_initial4_and_best4_give_different_packages_when_their_archived_packages_differ(tmp_path):
    """The archived control settings of a program with the new program's structure are reused:
    a first executable generation (initial4) and a revised, selected one (best4) of the same
    source task lend different settings, so the new packages differ; geometry stays the target's."""
    from clo.agents.synth import revise

    first = params_of(*PULL, task="OpenDrawer")
    best = copy.deepcopy(first)
    revise.revise(best, ["stuck:reach_handle", "final_reached_not_done"], set())   # two selected revisions
    best["fixes"] = ["loosen:reach_handle", "extend_final"]
    for kind, params in (("initial4", first), ("best4", best)):
        write_impl(tmp_path / kind, "OpenDrawer", params)
    target = [dict(p, name=p["name"].replace("handle", "door"), offset=[0.1, 0.2, 0.3]) for p in PULL]
    for p in target:
        p["tol"] = 0.05   # the target's own demos gave other settings
    new = {kind: params_of(*target, task="CloseDrawer") for kind in ("initial4", "best4")}
    used = {kind: transfer.reuse(new[kind], tmp_path / kind, lambda _: None) for kind in new}

    assert used == {"initial4": ["OpenDrawer"], "best4": ["OpenDrawer"]}
    assert new["initial4"] != new["best4"]
    reach = {kind: new[kind]["phases"][1] for kind in new}
    assert reach["initial4"]["tol"] == 0.01                       # the first generation's setting
    assert reach["best4"]["tol"] > 0.01 * 1.4                      # loosened by the revision, then lent
    assert new["best4"]["phases"][-1]["extend"] > new["initial4"]["phases"][-1]["extend"]
    assert all(p["offset"] == [0.1, 0.2, 0.3] for k in new for p in new[k]["phases"])   # geometry untouched
    assert any("reach_door.tol" in c for c in new["best4"]["reused"]["OpenDrawer"])


@pytest.mark.parametrize("diagnosis, phase, key", [
    ("stuck:reach_handle", 1, "tol"),
    ("missed_grasp", 2, "offset"),
    ("final_reached_not_done", 1, "offset"),   # a short last stroke: act 2 cm deeper
])
def test_a_revision_changes_the_parameters_it_diagnosed(diagnosis, phase, key):
    from clo.agents.synth.revise import revise

    params = params_of(*PULL)
    before = copy.deepcopy(params)
    changes, fixes, _ = revise(params, [diagnosis, diagnosis, "success"], set())
    assert changes and fixes
    assert params["phases"][phase][key] != before["phases"][phase][key]
    untouched = [i for i in range(len(PULL)) if i not in (phase, phase - 1)]
    assert all(params["phases"][i] == before["phases"][i] for i in untouched)


def test_revision_is_a_pattern_search_over_each_fixs_step():
    """A step that did not raise Train successes is retried at half size the other way; once it
    has shrunk away the next fix for the diagnosis is taken; a step that made the parent better
    is continued."""
    from clo.agents.synth.revise import next_steps, revise

    successes = {1: 4, 2: 3, 3: 4, 4: 4, 5: 6}
    tries = [{"parent": 1, "generation": 2, "fix": "deeper_interaction", "step": 1.0}]
    assert next_steps(tries, 1, successes) == {"deeper_interaction": -0.5}
    tries.append({"parent": 1, "generation": 3, "fix": "deeper_interaction", "step": -0.5})
    assert next_steps(tries, 1, successes) == {"deeper_interaction": 0.25}
    tries.append({"parent": 1, "generation": 4, "fix": "deeper_interaction", "step": 0.25})
    steps = next_steps(tries, 1, successes)
    assert steps == {"deeper_interaction": 0.0}                      # exhausted from this parent
    params = params_of(*PULL)
    before = copy.deepcopy(params)
    changes, fixes, taken = revise(params, ["final_reached_not_done"], steps)
    assert fixes == ["extend_final"] and taken == {"extend_final": 1.0}
    assert params["phases"][1] == before["phases"][1]               # the exhausted coordinate is left alone

    tries.append({"parent": 1, "generation": 5, "fix": "lower_grasp", "step": 0.5})   # 4 -> 6 successes
    assert next_steps(tries, 5, successes) == {"lower_grasp": 0.5}  # from the better child: keep going
    params = params_of(*PULL)
    revise(params, ["missed_grasp"], {"lower_grasp": 0.5})
    assert params["phases"][2]["offset"][2] == pytest.approx(-0.005)  # half the unit step (1 cm)
