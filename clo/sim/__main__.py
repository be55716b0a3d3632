"""Render a task's initial scene to PNG: the three policy cameras and a front view.

    python -m clo.sim TASK [--split train] [--index 0] [--out DIR] [--size 256]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mujoco
import numpy as np
from PIL import Image

from clo.sim.cases import make_case
from clo.sim.spec import POLICY_CAMERAS
from clo.sim.registry import get_task, make_env


def front_camera(env) -> mujoco.MjvCamera:
    """A free camera behind and above the robot, looking over it at the fixture it faces (+y)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    base = np.array(env.sim.data.get_body_xpos("robot0_base"))
    cam.lookat[:] = [base[0], base[1] + 0.45, 0.9]
    cam.distance, cam.azimuth, cam.elevation = 2.3, 65.0, -30.0
    return cam


def render_scene(task: str, split: str, index: int, out: Path, size: int) -> list[Path]:
    case = make_case(task, split, index)
    env = make_env(task, case)
    env.reset_to_case(case)
    m, d = env.sim.model._model, env.sim.data._data
    option = mujoco.MjvOption()
    option.geomgroup[0] = 0  # visual geoms only
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    with mujoco.Renderer(m, size, size) as r:
        for name in (*POLICY_CAMERAS, "front"):
            r.update_scene(d, camera=front_camera(env) if name == "front" else name, scene_option=option)
            path = out / f"{task}_{split}{index}_{name}.png"
            Image.fromarray(r.render()).save(path)
            paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m clo.sim", description=__doc__.split("\n")[0])
    ap.add_argument("task")
    ap.add_argument("--split", default="train", choices=["train", "val", "test"])
    ap.add_argument("--index", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("outputs/scenes"))
    ap.add_argument("--size", type=int, default=256)
    args = ap.parse_args(argv)
    try:
        get_task(args.task)
    except KeyError as err:
        print(err.args[0], file=sys.stderr)
        return 2
    for p in render_scene(args.task, args.split, args.index, args.out, args.size):
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
