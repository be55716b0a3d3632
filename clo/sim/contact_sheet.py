"""Render cases' initial scenes: the front view and the policy cameras, alone or as a contact sheet.

A contact sheet has one row per case: a label column (the case and its variation record, see
:mod:`clo.sim.variation_stats`) followed by one tile per view in :data:`VIEWS`, all square tiles of
the sheet's tile size. Only those cameras are rendered, at that size.
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image, ImageDraw, ImageFont  # noqa: E402

from clo.sim.cases import Case, make_cases  # noqa: E402
from clo.sim.registry import make_env  # noqa: E402
from clo.sim.spec import POLICY_CAMERAS  # noqa: E402
from clo.sim.variation_stats import case_variation  # noqa: E402

VIEWS = ("front", *POLICY_CAMERAS)
ROBOT_BASE = "robot0_base"
# The front view: behind and above the robot, looking over it at the fixture it faces.
FRONT_LOOKAHEAD = 0.45       # lookat point this far ahead of the base (m), ...
FRONT_LOOKAT_Z = 0.9         # ... at about worktop height
FRONT_DISTANCE = 2.3
FRONT_ELEVATIONS = (-45.0, -60.0, -75.0)   # degrees, the first that is clear
FRONT_AZIMUTH_OFFSET = -40.0  # degrees off the robot's heading, so the arm does not hide the fixture
CAMERA_MARGIN = 0.15         # the camera stays this far in front of a geom behind the robot
MIN_CAMERA_DISTANCE = 0.6
NEAR_LOOKAT = 0.5            # geoms this close to the lookat point belong to the view, not in its way
LABEL_WIDTH_TILES = 1.4      # the label column is this many tiles wide
BACKGROUND = (255, 255, 255)
INK = (20, 20, 20)


def base_heading(env) -> tuple[np.ndarray, float]:
    """The robot base's world position and heading (yaw, rad) from the simulator's body pose."""
    d = env.sim.data._data
    body = d.body(ROBOT_BASE)
    forward = body.xmat.reshape(3, 3)[:, 0]   # the base's +x is its forward direction
    return np.array(body.xpos), float(np.arctan2(forward[1], forward[0]))


def front_camera(env) -> mujoco.MjvCamera:
    """A free camera behind and above the robot, looking over it at the fixture it faces.

    Where something stands behind the robot (a wall, the facing run of a galley) the camera would
    sit in it: it then looks down more steeply (:data:`FRONT_ELEVATIONS`, the first with
    :data:`FRONT_DISTANCE` clear, else the clearest) and stays in front of the obstacle.
    """
    pos, yaw = base_heading(env)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = [pos[0] + FRONT_LOOKAHEAD * np.cos(yaw), pos[1] + FRONT_LOOKAHEAD * np.sin(yaw),
                     FRONT_LOOKAT_Z]
    cam.azimuth = float(np.degrees(yaw)) + FRONT_AZIMUTH_OFFSET
    m, d = env.sim.model._model, env.sim.data._data
    best = (-1.0, FRONT_ELEVATIONS[0])
    for elevation in FRONT_ELEVATIONS:
        best = max(best, (clear_distance(m, d, np.array(cam.lookat), camera_ray(cam.azimuth, elevation)), elevation))
        if best[0] >= FRONT_DISTANCE:
            break
    cam.distance, cam.elevation = best
    return cam


def camera_ray(azimuth: float, elevation: float) -> np.ndarray:
    """The unit direction from a free camera's lookat point to the camera (angles in degrees)."""
    az, el = np.radians(azimuth), np.radians(elevation)
    return -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def clear_distance(m, d, start: np.ndarray, direction: np.ndarray) -> float:
    """How far the camera may sit from ``start`` along ``direction``: up to :data:`FRONT_DISTANCE`,
    stopping :data:`CAMERA_MARGIN` short of the first geom that is neither part of the robot nor
    within :data:`NEAR_LOOKAT` of the start (the worktop the view looks at)."""
    robot_root = m.body_rootid[m.body(ROBOT_BASE).id]
    geomgroup = np.array([1, 1, 0, 0, 0, 0], dtype=np.uint8)  # collision and visual geoms
    geom_id = np.zeros(1, dtype=np.int32)
    travelled = 0.0
    while True:
        hit = mujoco.mj_ray(m, d, start + travelled * direction, direction, geomgroup, 1, -1, geom_id)
        if hit < 0 or travelled + hit >= FRONT_DISTANCE + CAMERA_MARGIN:
            return FRONT_DISTANCE
        travelled += hit
        if travelled > NEAR_LOOKAT and m.body_rootid[m.geom_bodyid[geom_id[0]]] != robot_root:
            return max(MIN_CAMERA_DISTANCE, travelled - CAMERA_MARGIN)
        travelled += 1e-3   # through the robot (or the fixture at the lookat point) and on


def render_views(env, size: int, views=VIEWS) -> dict[str, np.ndarray]:
    """RGB images (size x size) of the env's current state, one per view name."""
    m, d = env.sim.model._model, env.sim.data._data
    option = mujoco.MjvOption()
    option.geomgroup[0] = 0  # visual geoms only
    images = {}
    with mujoco.Renderer(m, size, size) as r:
        for name in views:
            r.update_scene(d, camera=front_camera(env) if name == "front" else name, scene_option=option)
            images[name] = r.render().copy()
    return images


def label_lines(case: Case, variation: dict) -> list[str]:
    """The label of a case: its id, then one line per variation dimension."""
    lines = [f"{case.split} {case.index}"]
    for key, value in variation.items():
        text = ", ".join(value) if isinstance(value, list) else str(value)
        lines.append(f"{key}: {text}")
    return lines


def _font(size: int):
    return ImageFont.load_default(size=max(9, size // 14))


def label_tile(lines: list[str], width: int, height: int) -> Image.Image:
    """A white tile with the lines written top-down, wrapped to the tile width."""
    img = Image.new("RGB", (width, height), BACKGROUND)
    draw, font = ImageDraw.Draw(img), _font(height)
    margin, y = 6, 4
    step = font.size + 3
    for line in lines:
        for part in _wrap(draw, font, line, width - 2 * margin):
            if y + step > height:
                return img
            draw.text((margin, y), part, fill=INK, font=font)
            y += step
    return img


def _wrap(draw, font, text: str, width: int) -> list[str]:
    words, out, cur = text.split(" "), [], ""
    for w in words:
        trial = f"{cur} {w}" if cur else w
        if cur and draw.textlength(trial, font=font) > width:
            out.append(cur)
            cur = "  " + w
        else:
            cur = trial
    return [*out, cur]


def header_height(size: int) -> int:
    return max(14, size // 8)


def sheet_size(n_cases: int, size: int) -> tuple[int, int]:
    """(width, height) of a contact sheet of n cases at tile size ``size``: header, then the rows."""
    return int(LABEL_WIDTH_TILES * size) + len(VIEWS) * size, header_height(size) + n_cases * size


def sheet_header(task: str, size: int) -> Image.Image:
    """The strip above the rows: the task over the label column, each view's name over its column."""
    width, _ = sheet_size(0, size)
    label_w, h = width - len(VIEWS) * size, header_height(size)
    strip = Image.new("RGB", (width, h), BACKGROUND)
    draw, font = ImageDraw.Draw(strip), ImageFont.load_default(size=int(h * 0.7))
    for x, text in [(0, task), *((label_w + i * size, name.removeprefix("robot0_")) for i, name in enumerate(VIEWS))]:
        draw.text((x + 6, h // 2), text, fill=INK, font=font, anchor="lm")
    return strip


def sheet_row(case: Case, variation: dict, images: dict[str, np.ndarray], size: int) -> Image.Image:
    """One contact-sheet row: the label column, then the views in :data:`VIEWS` order."""
    width, _ = sheet_size(1, size)
    row = Image.new("RGB", (width, size), BACKGROUND)
    label_w = width - len(VIEWS) * size
    row.paste(label_tile(label_lines(case, variation), label_w, size), (0, 0))
    for i, name in enumerate(VIEWS):
        row.paste(Image.fromarray(images[name]), (label_w + i * size, 0))
    return row


def contact_sheet(task: str, split: str, start: int, n: int, size: int) -> Image.Image:
    """Build each case's scene in turn (one env, reset to each case) and stack their rows."""
    sheet = Image.new("RGB", sheet_size(n, size), BACKGROUND)
    sheet.paste(sheet_header(task, size), (0, 0))
    top = header_height(size)
    env = None
    for i, case in enumerate(make_cases(task, split, n, start=start)):
        if env is None:
            env = make_env(task, case)
        env.reset_to_case(case)
        variation = case_variation(case, env.layout)
        sheet.paste(sheet_row(case, variation, render_views(env, size), size), (0, top + i * size))
    if env is not None:
        env.close()
    return sheet
