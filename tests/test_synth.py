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
    (root / name).mkdir(parents=True)
    (root / name / "params.json").write_text(json.dumps(params))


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


def test_generated_policy_succeeds_where_no_demo_had_the_drawer(compose, tmp_path):
    """Synthesize from 3 demos, then test on the 2 of 12 Test cases whose handle offset from the
    gripper is farthest from every demo's (chosen by distance alone, before any episode runs)."""
    import numpy as np

    from clo.cli import run_job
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
        return np.asarray(env.task_state()["handle_pos"]) - env.sim.data.get_site_xpos("gripper0_right_grip_site")

    demos = [handle_offset(c) for c in make_cases("OpenDrawer", "train", 3)]
    novelty = sorted(((min(np.linalg.norm(handle_offset(c) - d) for d in demos), i, c)
                      for i, c in enumerate(make_cases("OpenDrawer", "test", 12))), key=lambda x: -x[0])
    far = [c for _, _, c in novelty[:2]]
    assert novelty[1][0] > 0.3                       # 30+ cm from any demonstrated handle position
    iface = interface_dict("full", "OpenDrawer", "", cfg.task.horizon, cfg.obs.height, cfg.obs.width)
    results = ev.run(tmp_path / "run" / "generations" / "g01" / "policy", iface, far, "moved")
    ev.close()
    assert [r.success for r in results] == [True, True], [(r.case.case_id, r.steps, r.error) for r in results]
