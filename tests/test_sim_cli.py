"""python -m clo.sim: the variation stats (no simulator), the contact sheet, the front view's heading."""
from __future__ import annotations

import json
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
from PIL import Image

from clo.sim import kitchen_env
from clo.sim.__main__ import main
from clo.sim.contact_sheet import (FRONT_AZIMUTH_OFFSET, FRONT_DISTANCE, FRONT_ELEVATIONS, FRONT_LOOKAHEAD, FRONT_LOOKAT_Z,
                                   VIEWS, camera_ray, front_camera, label_lines, sheet_row, sheet_size)
from clo.sim.cases import make_case
from clo.sim.variation_stats import count_variations

TASK = "OpenDrawer"


def test_count_variations_counts_list_elements_and_keeps_key_order():
    records = [{"layout_family": "galley", "object_category": ["mug", "apple"]},
               {"layout_family": "L-shaped", "object_category": ["mug"], "hinge_side": "left"}]
    assert count_variations(records) == {
        "layout_family": {"L-shaped": 1, "galley": 1},
        "object_category": {"apple": 1, "mug": 2},
        "hinge_side": {"left": 1},
    }


def test_stats_prints_one_json_object_whose_scalar_counts_sum_to_n(capsys, monkeypatch):
    n = 12

    def no_simulator(*args, **kwargs):
        raise AssertionError("stats built the simulator")

    monkeypatch.setattr(kitchen_env.ManipulationEnv, "__init__", no_simulator)
    assert main(["stats", TASK, "--cases", str(n)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert (report["split"], report["start"], report["cases"]) == ("train", 0, n)
    counts = report["tasks"][TASK]
    for key in ("layout_family", "counter_segment", "object_category", "fixture_variant", "handle_type", "style",
                "texture_family", "light_setup"):
        assert key in counts, key
    for key, values in counts.items():
        if key != "object_category":
            assert sum(values.values()) == n, key
    assert sum(counts["object_category"].values()) >= n


def test_stats_unknown_task_is_a_clear_error(capsys):
    assert main(["stats", "NoSuchTask", "--cases", "1"]) == 2
    assert "unknown task 'NoSuchTask'" in capsys.readouterr().err


class _Env:
    """Just enough of a robosuite env for front_camera: a robot0_base body (with a geom of its own
    on the camera ray) at (1, 2) turned by ``yaw``, and optionally a wall 0.6 m behind the robot."""

    def __init__(self, yaw: float, wall: bool = False):
        wall_xml = (f"<body pos='{1 - 0.6 * np.cos(yaw)} {2 - 0.6 * np.sin(yaw)} 1' euler='0 0 {yaw}'>"
                    "<geom type='box' size='0.05 3 3'/></body>") if wall else ""
        on_ray = np.array([FRONT_LOOKAHEAD, 0.0, FRONT_LOOKAT_Z]) + camera_ray(FRONT_AZIMUTH_OFFSET, FRONT_ELEVATIONS[0])
        xml = ("<mujoco><compiler angle='radian'/><worldbody>"
               f"<body name='robot0_base' pos='1 2 0' euler='0 0 {yaw}'>"
               f"<geom size='0.1' pos='{' '.join(map(str, on_ray))}'/></body>"
               f"{wall_xml}</worldbody></mujoco>")
        m = mujoco.MjModel.from_xml_string(xml)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        self.sim = SimpleNamespace(model=SimpleNamespace(_model=m), data=SimpleNamespace(_data=d))


@pytest.mark.parametrize("yaw", [0.0, np.pi / 2, 2.5, -2.0])
def test_front_view_follows_the_robot_heading(yaw):
    cam = front_camera(_Env(yaw))
    heading = np.array([np.cos(yaw), np.sin(yaw)])
    ahead = np.asarray(cam.lookat[:2]) - np.array([1.0, 2.0])
    assert np.dot(ahead, heading) > 0.3 and abs(np.cross(heading, ahead)) < 1e-6
    assert np.isclose((cam.azimuth - FRONT_AZIMUTH_OFFSET - np.degrees(yaw) + 180) % 360, 180)
    assert cam.distance == FRONT_DISTANCE   # the robot's own geoms do not pull the camera in


def test_front_view_stays_in_front_of_a_wall_behind_the_robot():
    yaw = 0.3
    heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    assert front_camera(_Env(yaw)).elevation == FRONT_ELEVATIONS[0]
    cam = front_camera(_Env(yaw, wall=True))   # its face 0.55 m behind the base at (1, 2)
    camera = np.asarray(cam.lookat) + cam.distance * camera_ray(cam.azimuth, cam.elevation)
    assert np.dot(camera - np.array([1.0, 2.0, 0.0]), heading) > -0.55
    assert cam.elevation < FRONT_ELEVATIONS[0]


def test_a_sheet_row_is_its_label_then_one_tile_per_view():
    size, case = 48, make_case(TASK, "train", 3)
    variation = {"layout_family": "galley", "object_category": ["mug", "apple"]}
    assert label_lines(case, variation) == ["train 3", "layout_family: galley", "object_category: mug, apple"]
    images = {name: np.full((size, size, 3), 10 * i, np.uint8) for i, name in enumerate(VIEWS)}
    row = np.asarray(sheet_row(case, variation, images, size))
    width, _ = sheet_size(1, size)
    assert row.shape == (size, width, 3)
    label_w = width - len(VIEWS) * size
    for i in range(len(VIEWS)):
        assert (row[:, label_w + i * size:label_w + (i + 1) * size] == 10 * i).all()


@pytest.mark.slow
def test_grid_writes_a_contact_sheet_of_the_expected_size(tmp_path, capsys):
    out, size = tmp_path / "sheet.png", 64
    assert main([TASK, "--grid", "2", "--size", str(size), "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    with Image.open(out) as img:
        assert img.size == sheet_size(2, size)
        pixels = np.asarray(img.convert("RGB"))
    assert pixels.std() > 10  # rendered scenes, not a blank sheet
