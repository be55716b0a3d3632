"""Grasp plans (clo.demos.grasp) for every pickable category at any yaw, without a simulator."""
import numpy as np
import pytest

from clo.demos import grasp as gp
from clo.sim import objects as ob

PICK_GROUPS = ("graspable", "washable", "sink_food")
YAWS = np.radians([0, 45, 90, 135, -30])


def pickable():
    return sorted({c for g in PICK_GROUPS for c in ob.resolve(g)})


def line_angle(v) -> float:
    """Angle between the line along v and the x axis, in [0, pi/2]."""
    a = abs(np.arctan2(v[1], v[0])) % np.pi
    return min(a, np.pi - a)


def sep(u, v) -> float:
    """Angle between two lines (unit xy vectors), in [0, pi/2]."""
    return float(np.arccos(np.clip(abs(np.dot(u, v)), 0.0, 1.0)))


@pytest.mark.parametrize("category", pickable())
def test_every_pickable_category_fits_the_gripper_at_any_yaw(category):
    rng = np.random.default_rng(0)
    for _ in range(20):
        spec = ob.sample_object(rng, category)
        for yaw in YAWS:
            p = gp.plan(spec, [0.3, 0.2, 1.0], yaw)
            assert p.fits and p.width <= ob.GRIPPER_OPENING - 0.012, (category, p.width)
            assert np.linalg.norm(p.finger_axis) == pytest.approx(1.0)
            assert p.approach_z > p.top >= 1.0 + spec.half_height - 1e-9
            assert np.hypot(*(p.point[:2] - [0.3, 0.2])) <= ob.footprint_radius(spec)


def test_boxes_are_grasped_across_their_narrow_side():
    rng = np.random.default_rng(1)
    spec = ob.sample_object(rng, "boxed_food")          # half x 0.042-0.055: only y fits
    for yaw in YAWS:
        p = gp.plan(spec, [0, 0, 0], yaw)
        assert sep(p.finger_axis, [-np.sin(yaw), np.cos(yaw)]) < 1e-9
        assert p.width == pytest.approx(2 * spec.size[1])


def test_a_box_that_fits_both_ways_takes_the_side_nearer_the_preferred_axis():
    spec = ob.sample_object(np.random.default_rng(1), "butter")
    for yaw in np.radians([0, 30, 60, 100, 150]):
        p = gp.plan(spec, [0, 0, 0], yaw)
        assert line_angle(p.finger_axis) <= np.pi / 4 + 1e-9


def test_a_lying_bottle_is_grasped_across_its_axis_over_its_body():
    rng = np.random.default_rng(2)
    for cat in ("bottled_drink", "beer"):
        spec = ob.sample_object(rng, cat)
        for yaw in YAWS:
            p = gp.plan(spec, [0, 0, 0], yaw)
            axis = np.array([np.cos(yaw), np.sin(yaw)])
            assert sep(p.finger_axis, axis) == pytest.approx(np.pi / 2)
            along = p.point[:2] @ axis            # towards the bottom, away from the neck
            assert -0.5 * spec.size[0] < along < -0.2 * spec.size[0]
            assert p.width == pytest.approx(2 * spec.size[1])


@pytest.mark.parametrize("handle_deg", range(-180, 180, 15))
def test_mug_fingers_stay_clear_of_the_handle_at_any_handle_yaw(handle_deg):
    rng = np.random.default_rng(3)
    spec = ob.sample_object(rng, "mug", handle_angle=np.radians(handle_deg))
    for yaw in YAWS:
        p = gp.plan(spec, [0, 0, 0], yaw)
        handle = ob.handle_direction(spec, yaw)
        assert sep(p.finger_axis, handle) >= gp.HANDLE_CLEARANCE - 1e-9
        # and no further from the preferred axis (x) than the clearance needs
        assert line_angle(p.finger_axis) <= gp.HANDLE_CLEARANCE + 1e-9


def test_round_objects_take_the_preferred_axis():
    spec = ob.sample_object(np.random.default_rng(4), "can")
    p = gp.plan(spec, [0, 0, 0], 0.7, prefer=0.3)
    assert p.finger_axis == pytest.approx([np.cos(0.3), np.sin(0.3)])
    assert gp.GraspPlan(p.point, np.array([0.0, -1.0]), 0.05, 0.1, True).yaw == pytest.approx(-np.pi / 2)


@pytest.mark.slow
@pytest.mark.parametrize("task,category,yaw_deg", [
    ("PickPlaceCounterToCabinet", "bottled_drink", 90), ("PickPlaceCounterToCabinet", "boxed_food", 135),
    ("PickPlaceCounterToSink", "beer", 45), ("PickPlaceSinkToCounter", "butter", 90)])
def test_pick_experts_at_forced_yaws(task, category, yaw_deg):
    """The scripted pick experts succeed with yaw-dependent targets turned off the task's range
    (dev Train case 0; tools/pick_check.py runs the full category x yaw grid)."""
    import importlib.util
    from pathlib import Path

    from clo.sim.cases import make_case
    from clo.sim.registry import make_env

    path = Path(__file__).resolve().parents[1] / "tools" / "pick_check.py"
    spec = importlib.util.spec_from_file_location("pick_check", path)
    pc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pc)
    case = make_case(task, "train", 0)
    env = make_env(task, case)
    pc.force_target(env, pc.TARGETS[task], category, yaw_deg)
    res = pc.run(env, task, case)
    assert res["ok"], res
