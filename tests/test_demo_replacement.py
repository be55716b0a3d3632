"""Train cases are the cases with a successful demo: a Train case whose scripted expert fails gives
its demo slot to the next unused Train case of the same family, deterministically; run.json says
which and why, and the run goes on with the replaced cases (issue 13, part 4)."""
import json
from dataclasses import asdict

import h5py
import numpy as np
import pytest

import clo.demos.hdf5 as hdf5
from clo.demos.hdf5 import TRIES_PER_DEMO, export_demos, record_demos, replaced_cases
from clo.sim.cases import MAX_CASES_PER_SPLIT, SPLIT_OFFSET, SPLITS, make_cases

TASK, SEED_BASE = "OpenDrawer", 7919


class FakeEnv:
    def task_state(self):
        return {"open_fraction": 0.06, "handle_pos": [0.0, 0.0, 0.0]}


def fake_recorder(fail_ids, calls):
    """record_episode without a simulator: fails on the case ids in ``fail_ids``."""
    def record_episode(env, case, builder_kw):
        calls.append(case.case_id)
        n = 3
        ep = {"states": np.zeros((n, 4)), "actions": np.zeros((n, 12)), "rows": [{"x": np.zeros(2)}] * n,
              "initial": {}, "latches": ["{}"] * n, "model_file": "<mujoco/>", "geom_table": "{}",
              "ep_meta": json.dumps({"case": asdict(case)})}
        return ep, case.case_id not in fail_ids
    return record_episode


def demo_case_ids(path):
    with h5py.File(path, "r") as f:
        return [json.loads(f["data"][f"demo_{i}"].attrs["ep_meta"])["case"]["case_id"] for i in range(len(f["data"]))]


def test_a_failed_train_case_is_replaced_by_the_next_unused_one(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(hdf5, "record_episode", fake_recorder({1, 3}, calls))
    cases = make_cases(TASK, "train", 3, seed_base=SEED_BASE)
    records = record_demos(FakeEnv(), cases, tmp_path / "a.hdf5", seed_base=SEED_BASE)
    # slot 1: case 1 fails, then the next unused id 3 fails too, then 4 succeeds; slot 2 keeps case 2
    assert [r.case.case_id for r in records] == [0, 4, 2] and calls == [0, 1, 3, 4, 2]
    assert records[1].case == make_cases(TASK, "train", 1, seed_base=SEED_BASE, start=4)[0]
    assert demo_case_ids(tmp_path / "a.hdf5") == [0, 4, 2]  # the demos line up with the case list
    replaced = replaced_cases(records)
    assert [(r["split"], r["case_id"], r["replaced_by"]) for r in replaced] == [("train", 1, 3), ("train", 3, 4)]
    assert all(r["reason"].startswith("expert failed: no success in 3 steps (open_fraction 0.06)") for r in replaced)
    export_demos(tmp_path / "a.hdf5", tmp_path / "workspace.hdf5", "full")  # the agent's copy
    with h5py.File(tmp_path / "a.hdf5", "r") as f, h5py.File(tmp_path / "workspace.hdf5", "r") as w:
        assert [c["case_id"] for c in json.loads(f["data"].attrs["failed_cases"])] == [1, 3]
        assert "failed_cases" not in w["data"].attrs and len(w["data"]) == 3

    # deterministic: the same cases in a fresh file give the same list
    again = record_demos(FakeEnv(), cases, tmp_path / "b.hdf5", seed_base=SEED_BASE)
    assert [r.case for r in again] == [r.case for r in records]

    # resume: the kept demos and the remembered failures give the same list without simulating anything
    def no_simulation(*a, **k):
        raise AssertionError("simulated again on resume")
    monkeypatch.setattr(hdf5, "record_episode", no_simulation)
    resumed = record_demos(FakeEnv(), cases, tmp_path / "a.hdf5", seed_base=SEED_BASE)
    assert [r.case for r in resumed] == [r.case for r in records] and replaced_cases(resumed) == replaced


def test_an_interrupted_slot_resumes_on_the_same_replacement(tmp_path, monkeypatch):
    """Interrupted after case 1 failed and before its replacement was recorded: the resumed run
    does not simulate case 1 again and records the same replacement."""
    cases = make_cases(TASK, "train", 3, seed_base=SEED_BASE)
    calls = []
    failing = fake_recorder({1}, calls)

    def interrupted(env, case, kw):
        if case.case_id == 3:
            raise KeyboardInterrupt
        return failing(env, case, kw)
    monkeypatch.setattr(hdf5, "record_episode", interrupted)
    with pytest.raises(KeyboardInterrupt):
        record_demos(FakeEnv(), cases, tmp_path / "a.hdf5", seed_base=SEED_BASE)
    calls.clear()
    monkeypatch.setattr(hdf5, "record_episode", failing)
    records = record_demos(FakeEnv(), cases, tmp_path / "a.hdf5", seed_base=SEED_BASE)
    assert calls == [3, 2] and [r.case.case_id for r in records] == [0, 3, 2]


def test_replacement_ids_stay_in_the_train_range_and_never_meet_other_splits(tmp_path, monkeypatch):
    split = {"train": 10, "val": 10, "test": 30}  # split=source
    cases = {s: make_cases(TASK, s, split[s], seed_base=SEED_BASE) for s in SPLITS}
    fail = {c.case_id for c in cases["train"][::2]}  # every other Train case fails
    monkeypatch.setattr(hdf5, "record_episode", fake_recorder(fail, []))
    records = record_demos(FakeEnv(), cases["train"], tmp_path / "d.hdf5", seed_base=SEED_BASE)
    train = [r.case for r in records]
    assert len(train) == 10 and len({c.case_id for c in train}) == 10 and not {c.case_id for c in train} & fail
    assert [c.case_id for c in train if c.case_id >= 10] == [10, 11, 12, 13, 14]
    others = [c for s in ("val", "test") for c in cases[s]]
    assert all(SPLIT_OFFSET["train"] <= c.case_id < SPLIT_OFFSET["train"] + MAX_CASES_PER_SPLIT for c in train)
    assert not {c.case_id for c in train} & {c.case_id for c in others}
    assert not {c.seed for c in train} & {c.seed for c in others}  # not even the same initial state


def test_too_many_failures_are_a_clear_error(tmp_path, monkeypatch):
    cases = make_cases(TASK, "train", 2, seed_base=SEED_BASE)
    calls = []
    monkeypatch.setattr(hdf5, "record_episode", fake_recorder(set(range(100)), calls))
    with pytest.raises(RuntimeError, match=r"failed on 6 of the 6 OpenDrawer train cases tried for 2 demos"):
        record_demos(FakeEnv(), cases, tmp_path / "e.hdf5", seed_base=SEED_BASE)
    assert len(calls) == TRIES_PER_DEMO * len(cases)
    # without seed_base (python -m clo.demos) a failed case is an error, as before
    with pytest.raises(RuntimeError, match="scripted expert failed on OpenDrawer case 0"):
        record_demos(FakeEnv(), cases, tmp_path / "f.hdf5")
    calls.clear()
    with pytest.raises(ValueError, match="seed_base 1"):  # cases of another family are refused up front
        record_demos(FakeEnv(), cases, tmp_path / "g.hdf5", seed_base=1)
    assert calls == []


@pytest.mark.slow
def test_a_run_goes_on_with_the_replaced_train_case(compose, tmp_path, monkeypatch):
    """End to end: the expert 'fails' on Train case 0; the run records case 1's demo instead,
    evaluates Train on case 1 in every generation, finishes, and run.json names the replacement."""
    from clo.job.records import read_results
    from clo.job.runner import run_job

    real = hdf5.record_episode

    def failing_on_case_0(env, case, kw):
        ep, ok = real(env, case, kw)
        return ep, ok and case.case_id != 0
    monkeypatch.setattr(hdf5, "record_episode", failing_on_case_0)
    cfg = compose(["split.train=1", "split.val=1", "split.test=1", "budget.generations=2", "runtime.progress=false",
                   f"archive_root={tmp_path / 'archives'}"])
    run = tmp_path / "run"
    run_job(cfg, run, tmp_path)
    info = json.loads((run / "run.json").read_text())
    assert info["status"] == "done"
    assert [(r["split"], r["case_id"], r["replaced_by"]) for r in info["replaced_cases"]] == [("train", 0, 1)]
    assert info["replaced_cases"][0]["reason"].startswith("expert failed: no success in ")
    df = read_results(run / "results.parquet")
    assert set(df.loc[df.split == "train", "case_id"]) == {1} and df.loc[df.split == "train"].generation.nunique() == 2
    assert demo_case_ids(run / "demos" / "demos_full.hdf5") == [1]
