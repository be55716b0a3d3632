"""Opt-in tracking with the real libraries, offline: ``+tracking=wandb`` writes a W&B offline run and
``+tracking=mlflow`` an MLflow file-store run of a finished run directory, read back here (the W&B
run file record by record, MLflow through its client); BC training writes TensorBoard scalars.
The tracker tests skip when the ``tracking`` extra is absent."""
from __future__ import annotations

import importlib.util
import json
import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from hydra.types import RunMode

from clo.job.records import config_digest, write_results

needs_wandb = pytest.mark.skipif(importlib.util.find_spec("wandb") is None,
                                 reason="wandb not installed (pip install -e '.[tracking]')")
needs_mlflow = pytest.mark.skipif(importlib.util.find_spec("mlflow") is None,
                                  reason="mlflow not installed (pip install -e '.[tracking]')")
OVERRIDES = ["split.train=2", "split.val=2", "split.test=2", "budget.generations=2"]
# per generation: Train successes of 2, Validation successes of 2, the session's LLM calls and cost
GENERATIONS = {1: (1, 0, 3, 0.25), 2: (2, 1, 5, 0.5)}
TEST_SUCCESSES = 1  # of 2, generation 2 selected


@pytest.fixture(autouse=True)
def offline(monkeypatch, tmp_path):
    """No network and no files outside tmp_path for W&B."""
    for var, value in {"WANDB_MODE": "offline", "WANDB_SILENT": "true", "WANDB_CONFIG_DIR": tmp_path / "wbc",
                       "WANDB_CACHE_DIR": tmp_path / "wbcache", "WANDB_DATA_DIR": tmp_path / "wbdata"}.items():
        monkeypatch.setenv(var, str(value))


def finished_run(run_dir: Path, cfg) -> Path:
    """A done iterative run of ``cfg`` as clo leaves it: run.json (with cfg's digest, so clo skips it
    as finished), results.parquet with usage per generation, the selected package and a video."""
    run_dir.mkdir(parents=True)
    identity = {"run_id": run_dir.name, "experiment": "default", "task": "OpenDrawer", "obs": "full", "ref": "none",
                "model": "synth", "agent": "synth", "method": "iterative", "replicate": 0}
    rows = []
    for g, (train, val, calls, cost) in GENERATIONS.items():
        for split, k in (("train", train), ("val", val)):
            rows += [{**identity, "generation": g, "split": split, "case_id": i, "seed": i, "success": i < k,
                      "llm_calls": calls, "prompt_tokens": 10 * calls, "completion_tokens": calls,
                      "cost_usd": cost} for i in range(2)]
    rows += [{**identity, "generation": 2, "split": "test", "case_id": 200000 + i, "seed": i,
              "success": i < TEST_SUCCESSES, "llm_calls": 0, "prompt_tokens": 0, "completion_tokens": 0,
              "cost_usd": 0.0} for i in range(2)]
    df = pd.DataFrame(rows)
    df["selected"], df["first_executable"] = df["generation"] == 2, df["generation"] == 1
    write_results(df, run_dir / "results.parquet")
    (run_dir / "run.json").write_text(json.dumps({
        **identity, "status": "done", "outcome": "policy_selected", "generations": 2, "selected_generation": 2,
        "first_executable_generation": 1, "config_digest": config_digest(cfg), "test_successes": TEST_SUCCESSES,
        "test_episodes": 2}))
    (run_dir / "selected" / "policy").mkdir(parents=True)
    (run_dir / "selected" / "policy" / "policy.py").write_text("class Policy: ...\n")
    (run_dir / "test" / "videos" / "abc").mkdir(parents=True)
    (run_dir / "test" / "videos" / "abc" / "test_200000.mp4").write_bytes(b"\0" * 64)
    return run_dir


@pytest.fixture
def job(tmp_path):
    """(the job's config as a Hydra callback gets it, its finished run directory)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    from clo.config import CONF_DIR, register_configs

    register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=OVERRIDES, return_hydra_config=True)
    run_dir = tmp_path / "run"
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir, cfg.hydra.runtime.cwd, cfg.hydra.mode = str(run_dir), str(tmp_path), RunMode.RUN
    HydraConfig.instance().set_config(cfg)
    job_cfg = cfg.copy()
    with open_dict(job_cfg):
        del job_cfg["hydra"]
    return cfg, finished_run(run_dir, job_cfg)


def wandb_records(path: Path):
    """The records of a W&B run file (``run-ID.wandb``): a 7-byte header, then 32 KiB blocks of
    chunks (4-byte checksum, 2-byte length, 1-byte type: full, first, middle, last), each record
    one ``wandb_internal_pb2.Record``."""
    from wandb.proto import wandb_internal_pb2

    data, pos, buf = path.read_bytes(), 7, b""
    assert data[:4] == b":W&B"
    while pos + 7 <= len(data):
        left = 32768 - pos % 32768
        _, length, kind = struct.unpack("<IHB", data[pos:pos + 7]) if left >= 7 else (0, 0, 0)
        if kind == 0:
            pos += left
            continue
        buf = (b"" if kind in (1, 2) else buf) + data[pos + 7:pos + 7 + length]
        pos += 7 + length
        if kind in (1, 4):
            record = wandb_internal_pb2.Record()
            record.ParseFromString(buf)
            yield record


def read_wandb(run_file: Path) -> dict:
    """config, history rows (by step), summary and artifacts (name -> (type, files)) of a W&B run file."""
    out = {"config": {}, "history": {}, "summary": {}, "artifacts": {}}
    for r in wandb_records(run_file):
        kind = r.WhichOneof("record_type")
        if kind in ("run", "config"):
            updates = r.run.config.update if kind == "run" else r.config.update
            out["config"].update({u.key: json.loads(u.value_json) for u in updates})
        elif kind == "history":
            row = {i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in r.history.item}
            out["history"][row["_step"]] = row
        elif kind == "summary":
            out["summary"].update({i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in r.summary.update})
        elif kind == "artifact":
            out["artifacts"][r.artifact.name] = (r.artifact.type, sorted(m.path for m in r.artifact.manifest.contents))
    return out


@needs_wandb
def test_wandb_offline_run_holds_the_run(job):
    from clo.tracking.wandb_callback import WandbCallback

    cfg, run_dir = job
    WandbCallback().on_job_end(cfg)
    [run_file] = run_dir.glob("wandb/offline-run-*/run-*.wandb")
    got = read_wandb(run_file)
    assert got["config"]["split"]["train"] == 2 and got["config"]["task"]["name"] == cfg.task.name
    assert "hydra" not in got["config"]
    for g, (train, val, calls, cost) in GENERATIONS.items():
        row = got["history"][g]
        assert (row["train/success"], row["val/success"]) == (train / 2, val / 2)
        assert (row["llm/calls"], row["llm/cost_usd"]) == (calls, cost)
    summary = got["summary"]
    assert summary["test/success"] == TEST_SUCCESSES / 2 and summary["test/episodes"] == 2
    assert summary["llm/calls_total"] == 8 and summary["llm/cost_usd_total"] == 0.75
    assert summary["outcome"] == "policy_selected"
    assert got["artifacts"] == {"policy-run": ("policy", ["policy.py"]),
                                "videos-run": ("videos", ["test/videos/abc/test_200000.mp4"])}
    WandbCallback().on_job_end(cfg)  # the same finished run again (a rerun of the sweep): not logged twice
    assert len(list(run_dir.glob("wandb/offline-run-*"))) == 1


@needs_mlflow
def test_mlflow_file_store_run_holds_the_run(job):
    from mlflow.tracking import MlflowClient

    from clo.tracking.mlflow_callback import MlflowCallback

    cfg, run_dir = job
    MlflowCallback().on_job_end(cfg)
    client = MlflowClient(tracking_uri=(run_dir / "mlruns").as_uri())
    [run] = client.search_runs([client.get_experiment_by_name("default").experiment_id])
    rid = run.info.run_id
    assert run.info.status == "FINISHED" and run.info.run_name == "run"
    assert run.data.params["split.train"] == "2" and run.data.params["task.name"] == cfg.task.name
    assert run.data.tags["clo.task"] == "OpenDrawer" and run.data.tags["clo.outcome"] == "policy_selected"
    assert [(m.step, m.value) for m in client.get_metric_history(rid, "train/success")] == [(1, 0.5), (2, 1.0)]
    assert [(m.step, m.value) for m in client.get_metric_history(rid, "val/success")] == [(1, 0.0), (2, 0.5)]
    assert [m.value for m in client.get_metric_history(rid, "llm/calls")] == [3, 5]
    assert run.data.metrics["test/success"] == TEST_SUCCESSES / 2 and run.data.metrics["llm/cost_usd_total"] == 0.75
    assert {a.path for a in client.list_artifacts(rid)} == {"config.json", "selected_policy", "videos"}
    assert [a.path for a in client.list_artifacts(rid, "selected_policy")] == ["selected_policy/policy.py"]
    assert [a.path for a in client.list_artifacts(rid, "videos/test/videos/abc")] == [
        "videos/test/videos/abc/test_200000.mp4"]
    logged = json.loads(Path(client.download_artifacts(rid, "config.json", str(run_dir.parent))).read_text())
    assert logged["budget"]["generations"] == 2 and "hydra" not in logged
    MlflowCallback().on_job_end(cfg)  # not logged twice
    assert len(client.search_runs([run.info.experiment_id])) == 1


@pytest.mark.slow
@needs_wandb
@needs_mlflow
def test_tracking_options_log_a_clo_job(job):
    """``clo +tracking=[wandb,mlflow]`` on a finished run (clo skips it): both callbacks log it."""
    cfg, run_dir = job
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    done = subprocess.run([sys.executable, "-m", "clo", "+tracking=[wandb,mlflow]", *OVERRIDES,
                           f"hydra.run.dir={run_dir}"], cwd=run_dir.parent, env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "already done, skipped" in done.stderr + done.stdout
    assert len(list(run_dir.glob("wandb/offline-run-*/run-*.wandb"))) == 1
    assert len(list(run_dir.glob("mlruns/*/*/meta.yaml"))) == 1


def test_tracking_options_add_their_callbacks_and_are_off_by_default():
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.utils import get_class

    from clo.config import CONF_DIR, register_configs
    from clo.tracking.mlflow_callback import MlflowCallback
    from clo.tracking.wandb_callback import WandbCallback

    register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        default = compose(config_name="config", return_hydra_config=True).hydra.callbacks
        both = compose(config_name="config", overrides=["experiment=smoke", "+tracking=[wandb,mlflow]"],
                       return_hydra_config=True).hydra.callbacks
    assert set(default) == {"archive", "plan"}   # no tracker unless asked for
    assert get_class(both.wandb._target_) is WandbCallback and both.wandb.mode == "offline"
    assert get_class(both.mlflow._target_) is MlflowCallback and both.mlflow.tracking_uri is None


def test_a_missing_tracking_library_names_the_extra(monkeypatch):
    from clo.tracking.mlflow_callback import MlflowCallback
    from clo.tracking.wandb_callback import WandbCallback

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name in ("wandb", "mlflow")
                        else real(name, *a))
    for callback, option in ((WandbCallback, "wandb"), (MlflowCallback, "mlflow")):
        with pytest.raises(ImportError, match=rf"\+tracking={option} needs the {option} package.*\[tracking\]"):
            callback()


def test_bc_training_writes_the_loss_curve_to_tensorboard(tmp_path):
    pytest.importorskip("robomimic")
    import clo.bc  # noqa: F401  first: marks triton absent before torch loads
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from test_bc_train import CAMERAS, LOW_DIM, synthetic_recorder, tiny_schedule

    from clo.bc.train import train_bc
    from clo.demos import hdf5
    from clo.sim.cases import make_cases

    demos = tmp_path / "demos.hdf5"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(hdf5, "record_episode", synthetic_recorder(9))
        hdf5.record_demos(None, make_cases("OpenDrawer", "train", 2), demos, camera_fields=tuple(CAMERAS))
    train_bc(demos, tmp_path / "bc", tiny_schedule(2), CAMERAS, LOW_DIM, progress=False)
    board = EventAccumulator(str(tmp_path / "bc" / "tensorboard"))
    board.Reload()
    losses = board.Scalars("train/Loss")
    assert [e.step for e in losses] == [1, 2]
    state = json.loads((tmp_path / "bc" / "checkpoints" / "train_state.json").read_text())
    assert state["epochs"] == 2 and all(math.isfinite(e.value) for e in losses)


def test_read_run_without_results_logs_the_status(tmp_path):
    """A run that failed before any episode still has its status logged (no generations, no Test)."""
    from clo.tracking import read_run

    (tmp_path / "run.json").write_text(json.dumps({"run_id": "r", "status": "failed", "task": "OpenDrawer"}))
    run = read_run(tmp_path)
    assert run.summary["status"] == "failed" and run.generations == [] and "test/success" not in run.summary
    assert read_run(tmp_path / "missing") is None
