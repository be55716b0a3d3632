"""The agent's copy of the demos holds only what the obs option permits (issue 17): the option's
observation fields, the actions and the shared meta; never simulator state, model XML, latches,
the case seed or the sampled layout (object poses), under any option."""
import json

import h5py
import numpy as np
import pytest

from clo.demos.hdf5 import WORKSPACE_META, export_demos, write_demo
from clo.obs.schema import ABLATIONS, FIELDS, present_fields

PRIVILEGED_DATASETS = {"states", "latches"}
PRIVILEGED_ATTRS = {"model_file", "failed_cases"}


def full_demo(n: int = 4) -> dict:
    """A demo as record_episode writes it, with every schema field per step or at step 0."""
    rows = [{f.name: np.zeros(2) for f in FIELDS if not f.lazy} for _ in range(n)]
    meta = {"task": "OpenDrawer", "instruction": "open the drawer",
            "case": {"task": "OpenDrawer", "split": "train", "index": 0, "case_id": 0, "seed": 123},
            "robot_base_pos": [0.1, -0.4], "object_cfgs": [{"name": "obj", "pos": [0.2, 0.3, 0.9]}],
            "fixture_classes": {"drawer": "drawer"}, "variation": {"layout_family": "galley"}}
    return {"states": np.zeros((n, 5)), "actions": np.zeros((n, 12)), "rows": rows,
            "initial": {f.name: np.zeros(3) for f in FIELDS if f.lazy}, "latches": ["{}"] * n,
            "model_file": "<mujoco/>", "ep_meta": json.dumps(meta), "geom_table": "[]"}


@pytest.mark.parametrize("option", sorted(ABLATIONS))
def test_workspace_demos_hold_no_privileged_field(tmp_path, option):
    src, dst = tmp_path / "demos_full.hdf5", tmp_path / "demos.hdf5"
    with h5py.File(src, "w") as f:
        data = f.create_group("data")
        data.attrs["failed_cases"] = "[]"
        for i in range(2):
            write_demo(data.create_group(f"demo_{i}"), full_demo())
    export_demos(src, dst, option)
    allowed = {f.name for f in present_fields(option)}
    with h5py.File(dst, "r") as w, h5py.File(src, "r") as f:
        assert set(w["data"].attrs) <= {"env_args"}
        for name, g in w["data"].items():
            assert not PRIVILEGED_DATASETS & set(g.keys()), name
            assert not PRIVILEGED_ATTRS & set(g.attrs), name
            assert set(json.loads(g.attrs["ep_meta"])) == set(WORKSPACE_META)
            assert set(g["obs"].keys()) == allowed & set(f["data"][name]["obs"].keys())
            assert ("geom_table" in g.attrs) == ("geom_table" in allowed)
            assert np.array_equal(g["actions"][()], f["data"][name]["actions"][()])
        # the run directory's copy keeps what demo replay needs
        assert {"states", "latches"} <= set(f["data"]["demo_0"].keys())
        assert "model_file" in f["data"]["demo_0"].attrs
