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
