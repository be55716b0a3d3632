"""method=bc end to end: demos with cameras every step, a tiny robomimic BC-Transformer training
(1 epoch, 2 demos), the frozen checkpoint evaluated on a Test episode in the policy sandbox, the run
resumed without retraining, and Table I's measured row."""
from __future__ import annotations

import json

import pytest

from clo.config import ConfigError, job_config
from clo.job.records import read_results
from clo.job.runner import run_job
from clo.job.validate import validate

import clo.bc  # noqa: E402,F401  first: marks triton absent before torch loads (clo/bc/__init__.py)
pytest.importorskip("robomimic")

TINY = ["method=bc", "task=turn_off_sink_faucet", "split.train=2", "split.val=0", "split.test=1", "task.horizon=30",
        "method.epochs=1", "method.steps_per_epoch=2", "method.batch_size=2", "method.context_length=2",
        "method.embed_dim=32", "method.num_layers=1", "method.num_heads=2", "obs.height=64", "obs.width=64",
        "method.image_size=32", "runtime.progress=false"]


@pytest.fixture(scope="module")
def bc_run(compose, tmp_path_factory):
    root = tmp_path_factory.mktemp("bc")
    summary = run_job(compose(TINY), root / "run", root)
    return root / "run", summary, root


@pytest.mark.slow  # demos with cameras every step, training, a sandboxed torch policy: ~2.5 min
def test_bc_run_trains_freezes_and_tests_in_the_sandbox(bc_run):
    run, summary, _ = bc_run
    info = json.loads((run / "run.json").read_text())
    assert info["status"] == "done" and info["model"] == "bc_transformer" and info["agent"] == "none"
    assert info["bc"]["epochs"] == 1 and info["bc"]["parameters"] > 0 and info["bc"]["train_s"] > 0
    assert info["bc"]["schedule"]["name"] == "cpu" and info["bc"]["demos"] == 2
    assert info["generations"] is None and info["budget"] is None  # training spends no generation budget
    assert (run / "selected" / "policy" / "checkpoint.pth").is_file()
    df = read_results(run / "results.parquet")
    assert list(df["split"]) == ["test"] and bool(df["selected"].iloc[0])
    episode = json.loads((run / "test" / "episodes.json").read_text())[0]
    assert episode["error_kind"] in (None, ""), episode  # the policy ran every step in the sandbox
    assert episode["steps"] == 30 or episode["success"]
    assert summary["test_episodes"] == 1


@pytest.mark.slow  # demos with cameras every step, training, a sandboxed torch policy: ~2.5 min
def test_bc_run_resumes_without_training_again(bc_run, compose):
    run, _, root = bc_run
    before = json.loads((run / "run.json").read_text())["bc"]["train_s"]
    again = run_job(compose(TINY), run, root)   # a finished run: its summary, nothing re-run
    assert again["test_episodes"] == 1
    assert json.loads((run / "run.json").read_text())["bc"]["train_s"] == before


@pytest.mark.slow  # demos with cameras every step, training, a sandboxed torch policy: ~2.5 min
def test_table1_shows_the_measured_bc_row(bc_run):
    from multirun_analysis.load import load_runs
    from multirun_analysis.tables import table1

    run, _, _ = bc_run
    df, skipped = load_runs([run])
    assert not skipped
    table = table1(df)
    labels = [r[0] for r in table.rows]
    assert "BC-Transformer-2 (measured, robomimic)" in labels
    row = table.rows[labels.index("BC-Transformer-2 (measured, robomimic)")]
    assert "/1" in row[1]  # successes/cases beside the percentage


def test_bc_refuses_references_and_mismatched_image_size(compose):
    with pytest.raises(ConfigError, match="ref=none"):
        validate(job_config(compose(["method=bc", "ref=best4"])))
    with pytest.raises(ConfigError, match="image_size"):
        validate(job_config(compose(["method=bc", "method.image_size=48"])))
