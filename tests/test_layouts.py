"""Kitchen layouts (clo.sim.layouts) and the task frame (clo.sim.frame) on the dev case family."""
from __future__ import annotations

import collections
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from clo.sim import layouts
from clo.sim import scene as sc
from clo.sim.cases import make_case
from clo.sim.frame import TaskFrame
from clo.sim.registry import TASKS, get_task

N_CASES = 40
# What the layout adds around the task's run (everything else is the task's own fixtures and run).
KITCHEN_PREFIXES = ("corner_", "wall_", "island_behind", "run_behind", "peninsula_behind", "island_back")


def layouts_of(task: str, n: int = N_CASES):
    env_class = get_task(task).env_class()
    return [env_class.layout_for(make_case(task, "train", i)) for i in range(n)]


@pytest.fixture(scope="module")
def all_layouts():
    return {task: layouts_of(task) for task in TASKS}


def kitchen_boxes(layout):
    """(name, x0, x1, y0, y1) in the task frame of every box the kitchen plan added."""
    (kitchen,) = layout.fixtures
    out = []
    for body in kitchen:
        name = body.get("name")
        if not name.startswith(KITCHEN_PREFIXES) or name == "wall":
            continue
        bx, by, _ = (float(v) for v in body.get("pos").split())
        for g in body.iter("geom"):
            gx, gy, _ = (float(v) for v in g.get("pos").split())
            hx, hy, _ = (float(v) for v in g.get("size").split())
            out.append((name, bx + gx - hx, bx + gx + hx, by + gy - hy, by + gy + hy))
    return out


def test_task_frame_round_trip_and_axis_aligned_rotations():
    for k in range(4):
        f = TaskFrame((1.5, -2.0, 0.0), k * np.pi / 2)
        assert set(np.abs(f.rot).ravel()) <= {0.0, 1.0}   # exactly axis-aligned
        p = np.array([0.3, -0.4, 0.9])
        np.testing.assert_allclose(f.point_to_task(f.point_to_world(p)), p, atol=1e-12)
        np.testing.assert_allclose(f.to_task(f.to_world(p)), p, atol=1e-12)
    f = TaskFrame((0.0, 0.0, 0.0), np.pi / 2)
    np.testing.assert_allclose(f.to_world([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])


def test_every_family_and_segment_is_reachable(all_layouts):
    seen = collections.Counter()
    for lays in all_layouts.values():
        for lay in lays:
            v = lay.meta["variation"]
            seen[(v["layout_family"], v["counter_segment"])] += 1
    assert {f for f, _ in seen} == set(layouts.FAMILIES)
    expected = {(f, s.name) for f, segs in layouts.FAMILIES.items() for s in segs}
    assert set(seen) == expected


def test_segments_hold_only_the_fixtures_the_blueprints_put_there(all_layouts):
    kinds = {"OpenDrawer": "drawer", "CloseDrawer": "drawer", "TurnOnStove": "stove",
             "OpenCabinet": "cabinet", "StartCoffeeMachine": "coffee_machine", "TurnOnMicrowave": "microwave",
             "TurnOnSinkFaucet": "sink", "PickPlaceCounterToSink": "sink"}
    for task, kind in kinds.items():
        for lay in all_layouts[task]:
            v = lay.meta["variation"]
            seg = next(s for s in layouts.FAMILIES[v["layout_family"]] if s.name == v["counter_segment"])
            assert kind in seg.kinds, (task, v)


def test_same_case_same_layout():
    for task in ("OpenDrawer", "PickPlaceCounterToSink", "TurnOnMicrowave"):
        a, b = layouts_of(task, 3), layouts_of(task, 3)
        for la, lb in zip(a, b):
            assert [ET.tostring(f) for f in la.fixtures] == [ET.tostring(f) for f in lb.fixtures]
            assert (la.robot_pos, la.robot_yaw, la.frame) == (lb.robot_pos, lb.robot_yaw, lb.frame)
            assert [vars(o) for o in la.objects] == [vars(o) for o in lb.objects]
            assert la.meta == lb.meta


def test_robot_yaw_follows_the_segment(all_layouts):
    for lays in all_layouts.values():
        for lay in lays:
            v = lay.meta["variation"]
            seg = next(s for s in layouts.FAMILIES[v["layout_family"]] if s.name == v["counter_segment"])
            assert lay.frame[3] == pytest.approx(seg.yaw)
            assert lay.robot_yaw == pytest.approx(seg.yaw + np.pi / 2)
            np.testing.assert_allclose(lay.task_frame.xy_to_world(lay.robot_task_pos()), lay.robot_pos, atol=1e-9)


def test_robot_footprint_clear_of_the_other_segments(all_layouts):
    """The base's box (with the spec's jitter, over every case) keeps DRIVE_ROOM from every
    corner run, side wall, facing run and island the kitchen adds."""
    room = sc.DRIVE_ROOM - 1e-6
    near = []
    for task, lays in all_layouts.items():
        for lay in lays:
            rx, ry = lay.robot_task_pos()
            fx0, fx1 = rx - sc.BASE_HALF_WIDTH, rx + sc.BASE_HALF_WIDTH
            fy0, fy1 = ry - sc.BASE_BACK_EXTENT, ry + sc.BASE_FRONT_EXTENT
            for name, x0, x1, y0, y1 in kitchen_boxes(lay):
                gap = max(x0 - fx1, fx0 - x1, y0 - fy1, fy0 - y1)
                assert gap >= min(room, 0.20), (task, name, gap)
                near.append(gap)
    assert min(near) < 1.0   # corners and facing runs do come near the robot sometimes


def test_variation_record(all_layouts):
    for lays in all_layouts.values():
        for lay in lays:
            v = lay.meta["variation"]
            assert isinstance(v["layout_family"], str) and isinstance(v["counter_segment"], str)
            assert v["object_category"] == sorted({o.category for o in lay.objects})


def test_site_and_object_positions_round_trip_through_the_world():
    """A fixture body's task-frame position read back through the simulator (at a world yaw that is
    not 0) equals the one the task built; objects are placed in the world from their specs."""
    from clo.sim.registry import make_env

    case = next(c for c in (make_case("OpenDrawer", "train", i) for i in range(40))
                if get_task("OpenDrawer").env_class().layout_for(c).frame[3] != 0.0)
    env = make_env("OpenDrawer", case)
    env.reset_to_case(case)
    assert env.frame.yaw != 0.0
    (kitchen,) = env.layout.fixtures
    for body in kitchen:
        built = np.array([float(v) for v in body.get("pos").split()])
        np.testing.assert_allclose(env.body_pos(body.get("name")), built, atol=2e-5)  # MJCF: 6 digits
    world = np.array(env.sim.data.get_site_xpos("gripper0_right_grip_site"))
    np.testing.assert_allclose(env.frame.point_to_world(env.eef_pos()), world, atol=1e-12)
    for spec in env.layout.objects:
        np.testing.assert_allclose(env.obj_pos(spec.name)[:2], spec.pos[:2], atol=0.01)
    env.set_obj_pose(spec.name, [0.1, 0.3, 1.2], yaw=0.4)
    np.testing.assert_allclose(env.obj_pos(spec.name), [0.1, 0.3, 1.2], atol=1e-9)
    assert env.obj_yaw(spec.name) == pytest.approx(0.4)
