"""Read demonstrations from the workspace's HDF5 file into plain arrays for analysis."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import json

import h5py
import numpy as np

CAMERA_SUFFIXES = ("_image", "_depth", "_points", "_segmentation")


@dataclass
class Demo:
    name: str
    eef: np.ndarray            # (T, 3) world-frame end-effector positions
    eef_quat: np.ndarray       # (T, 4) world-frame end-effector orientation (x, y, z, w)
    gripper_cmd: np.ndarray    # (T,) gripper action
    contact: np.ndarray | None # (T,) gripper contact, when the obs option has contact
    base_pos: np.ndarray       # (3,) arm base (the controller frame) at step 0
    base_quat: np.ndarray      # (4,)
    base_path: np.ndarray      # (T, 3) arm base per step (it moves when the demo drives the base)
    base_cmd: np.ndarray       # (T, 2) base forward / side velocity actions
    obs0: dict                 # the step-0 observation as a policy would see it (camera fields included)
    instruction: str = ""


def load_demos(path: Path, camera_names: list[str]) -> list[Demo]:
    demos = []
    with h5py.File(path, "r") as f:
        for name in sorted(f["data"], key=lambda n: int(n.split("_")[1])):
            g = f["data"][name]
            obs = g["obs"]
            obs0 = {"camera_names": list(camera_names)}
            for key, ds in obs.items():
                obs0[key] = ds[0]
            if "geom_table" in g.attrs:
                obs0["geom_table"] = json.loads(g.attrs["geom_table"])
            demos.append(Demo(
                name=name, eef=obs["robot0_eef_pos"][()], eef_quat=obs["robot0_eef_quat"][()], gripper_cmd=g["actions"][:, 6],
                contact=obs["contact_gripper"][()].astype(bool) if "contact_gripper" in obs else None,
                base_pos=obs["robot0_base_pos"][0], base_quat=obs["robot0_base_quat"][0],
                base_path=obs["robot0_base_pos"][()], base_cmd=g["actions"][:, 7:9], obs0=obs0,
                instruction=json.loads(g.attrs["ep_meta"]).get("instruction", "")))
    return demos
