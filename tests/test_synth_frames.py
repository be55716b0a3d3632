"""The synthesizer writes its policies in frames a policy can compute at run time (the arm base at
step 0), so a package works at any heading of the kitchen; and it grounds the instruction's
object names, multi-word ones included (dev family only)."""
from __future__ import annotations

import numpy as np
import pytest

from clo.agents.synth.templates import perception


def test_a_turned_kitchen_keeps_every_base_frame_fact():
    """Layout.turned turns the kitchen, the task frame and the robot together: the handle seen
    from the robot's base is where it was, while its world position turns."""
    from clo.sim.cases import make_cases
    from clo.sim.registry import get_task

    cls = get_task("OpenDrawer").env_class()
    lay = cls.layout_for(make_cases("OpenDrawer", "test", 1)[0])
    for k in (1, 2, 3):
        t = lay.turned(k)
        assert t.frame[3] == pytest.approx(lay.frame[3] + k * np.pi / 2)
        assert t.robot_yaw == pytest.approx(lay.robot_yaw + k * np.pi / 2)
        assert t.robot_task_pos() == pytest.approx(lay.robot_task_pos(), abs=1e-9)
        assert not np.allclose(t.robot_pos[:2], lay.robot_pos[:2])
    assert lay.turned(4) is lay


@pytest.mark.parametrize("instruction, named", [
    ("Pick the bell pepper from the counter and place it in the sink.", ["bell_pepper", None]),
    ("Pick the cups from the counter and place them in the cabinet.", ["cup", "cabinet"]),
    ("Pick the pepper from the sink and place it on the counter.", ["pepper", None]),
])
def test_instruction_names_are_grounded_as_whole_phrases(instruction, named):
    table = [{"class": c} for c in ("bell_pepper", "pepper", "cup", "sink", "counter", "cabinet")]
    obs = {"geom_table": table, "instruction": instruction}
    spec = {"exclude": ["sink", "counter"]}
    assert [perception.named_class(obs, dict(spec, named=k)) for k in (0, 1)] == named


def test_orientations_round_trip_through_the_base_frame():
    from clo.agents.synth.analysis import quat_in_base

    rng = np.random.default_rng(0)
    for _ in range(200):
        base, eef = (q / np.linalg.norm(q) for q in rng.normal(size=(2, 4)))
        base[:2] = 0  # a base turned about z only
        base /= np.linalg.norm(base)
        rel = quat_in_base(base, eef)
        again = perception.quat_to_mat(base) @ perception.quat_to_mat(rel)
        assert np.allclose(again, perception.quat_to_mat(eef), atol=1e-9)


@pytest.mark.slow
def test_a_synthesized_policy_succeeds_on_the_same_case_turned_by_90_180_and_270_degrees(
        compose, tmp_path, monkeypatch):
    """Synthesize generation 1 from 4 dev demos, take the first dev Test case it solves, and run
    that case again with the whole kitchen (and the robot) turned by 90, 180 and 270 degrees."""
    from clo.job.runner import run_job
    from clo.runtime.evaluator import Evaluator
    from clo.sim.cases import make_cases
    from clo.sim.registry import get_task

    cfg = compose(["task=open_drawer", "split.train=4", "split.val=0", "split.test=0", "budget.generations=1",
                   "runtime.progress=false", "runtime.workers=1", "export_archive=false"])
    run_job(cfg, tmp_path / "run", tmp_path)
    policy = tmp_path / "run" / "generations" / "g01" / "policy"
    iface = (tmp_path / "run" / "workspace" / "interface.json").read_text()
    import json

    iface = json.loads(iface)
    ev = Evaluator(cfg.task.name, cfg.task.horizon, cfg.obs, cfg.runtime, tmp_path / "scratch")
    solved = None
    for case in make_cases("OpenDrawer", "test", 4):
        if ev.run(policy, iface, [case], "yaw 0")[0].success:
            solved = case
            break
    assert solved is not None, "generation 1 solved none of 4 dev Test cases"
    cls = get_task("OpenDrawer").env_class()
    outcomes = {}
    for k in (1, 2, 3):
        monkeypatch.setattr(cls, "quarter_turns", k)
        ev.close()
        ev = Evaluator(cfg.task.name, cfg.task.horizon, cfg.obs, cfg.runtime, tmp_path / f"scratch{k}")
        result = ev.run(policy, iface, [solved], f"turned {k * 90}")[0]
        outcomes[k * 90] = (result.success, result.steps)
    ev.close()
    assert all(ok for ok, _ in outcomes.values()), outcomes


def test_the_instruction_picks_which_of_several_parts():
    """"Turn on the front left burner": of the stove's knob parts, those whose names carry the
    instruction's distinguishing words (not every knob at once)."""
    parts = ["knob_front_left_cap", "knob_front_left_fin", "knob_front_right_cap", "knob_rear_left_cap", "grate"]
    table = [{"id": i, "class": "stove", "instance": "stove", "part": p} for i, p in enumerate(parts)]
    obs = {"geom_table": table, "instruction": "Turn on the front left burner of the stove."}
    picked = perception.label_instances(obs, {"mode": "label", "class": "stove", "part": "knob", "qualified": True})
    assert picked == {"stove": [0, 1]}
    every = perception.label_instances(obs, {"mode": "label", "class": "stove", "part": "knob"})
    assert every == {"stove": [0, 1, 2, 3]}
