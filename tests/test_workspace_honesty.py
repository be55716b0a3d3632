"""What reaches the agent: after a run, every file in the workspace holds only the interface's
fields and the protocol's feedback (Train outcomes, errors and traces; Validation aggregates),
nothing of the simulator's state (latches, object poses) and nothing of Test.

The allowed fields are written out here, from the protocol (shared/spec/design.md), not read
from the code that writes the files: a writer that starts passing more fails this test."""
from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest

#: Train feedback per episode: outcome, error and the policy's own trace
EPISODE_KEYS = {"case_id", "split", "seed", "success", "steps", "horizon", "error", "error_kind", "error_step",
                "sim_s", "policy_s", "traceback", "last_phase", "phase_sequence", "frames"}
TRACE_FIELDS = {"actions", "contact_gripper", "eef_pos", "gripper_qpos", "phase"}
VALIDATION_KEYS = {"generation", "successes", "episodes"}
HISTORY_KEYS = {"generation", "executable", "train_successes", "train_episodes", "val_successes", "val_episodes",
                "attempts", "train_rate", "val_rate", "policy_written"}
CURRENT_KEYS = {"generation", "revise_from", "reason", "error", "traceback"}
DEMO_META_KEYS = {"task", "instruction"}
DEMO_DATASETS = {"actions", "dones", "rewards", "obs"}


def check_demos(path: Path, fields: set[str]) -> None:
    with h5py.File(path, "r") as f:
        assert set(f["data"].attrs) <= {"env_args", "total"}, dict(f["data"].attrs)
        for name, g in f["data"].items():
            assert set(g) <= DEMO_DATASETS, (name, set(g))
            assert set(g["obs"]) <= fields, set(g["obs"]) - fields
            assert set(json.loads(g.attrs["ep_meta"])) <= DEMO_META_KEYS, g.attrs["ep_meta"]
            assert set(g.attrs) <= {"ep_meta", "geom_table", "num_samples"}, set(g.attrs)
            if "geom_table" in g.attrs:
                assert "geom_table" in fields


def check_feedback(path: Path) -> None:
    name = path.name
    if name == "train_episodes.json":
        for ep in json.loads(path.read_text()):
            assert set(ep) <= EPISODE_KEYS, set(ep) - EPISODE_KEYS
            assert ep["split"] == "train"
    elif name == "train_traces.npz":
        for key in np.load(path, allow_pickle=False).files:
            assert key.split("_", 2)[2] in TRACE_FIELDS, key
    elif name in ("val_summary.json", "validation_summary.json"):
        assert set(json.loads(path.read_text())) <= VALIDATION_KEYS
    elif name == "history.json":
        for row in json.loads(path.read_text()):
            assert set(row) <= HISTORY_KEYS, set(row) - HISTORY_KEYS
    elif name == "current.json":
        assert set(json.loads(path.read_text())) <= CURRENT_KEYS
    else:
        assert path.suffix == ".png" and path.parent.name == "frames", path


@pytest.mark.slow
def test_no_workspace_file_carries_a_field_outside_the_interface_and_the_feedback(compose, tmp_path):
    from clo.job.runner import run_job

    cfg = compose(["task=turn_on_microwave", "split.train=2", "split.val=1", "split.test=2", "budget.generations=2",
                   "task.horizon=80", "runtime.progress=false", "export_archive=false"])
    run_job(cfg, tmp_path / "run", tmp_path)
    ws = tmp_path / "run" / "workspace"
    iface = json.loads((ws / "interface.json").read_text())
    fields = set(iface["fields"])
    rows = pd.read_parquet(tmp_path / "run" / "results.parquet")
    test_seeds = {str(s) for s in rows[rows.split == "test"].seed}
    seen = set()
    for path in sorted(p for p in ws.rglob("*") if p.is_file()):
        rel = path.relative_to(ws)
        top = rel.parts[0]
        seen.add(top)
        if top in ("policy", "notes"):        # the agent's own code and notes
            continue
        if top in ("interface.json", "interface.md"):
            continue
        if top == "demos":
            check_demos(path, fields)
        elif top == "feedback":
            check_feedback(path)
        else:
            pytest.fail(f"unexpected workspace file {rel}")
        if path.suffix in (".json", ".md"):
            text = path.read_text()
            assert "latch" not in text, rel
            assert not any(s in text for s in test_seeds), f"{rel} names a Test case's seed"
    assert {"demos", "feedback", "interface.json"} <= seen
    assert test_seeds  # the run had Test cases; none of them reached the workspace
