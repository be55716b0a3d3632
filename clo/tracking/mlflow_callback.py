"""``+tracking=mlflow``: each finished job becomes an MLflow run, in a local file store by default.

Logged: the composed config (flattened into params, and whole as the artifact ``config.json``);
per generation (the step) Train and Validation success and the agent session's LLM usage; Test
success, usage totals and the outcome as metrics and tags; the selected policy package
(``selected_policy/``) and the rollout videos (``videos/``) as artifacts. Default store:
``file:<dir>/mlruns`` (dir: the sweep directory, or the run directory of a single run); the
experiment is the run's ``experiment`` unless one is given. MLflow 3 refuses file stores unless
``MLFLOW_ALLOW_FILE_STORE`` is set; the callback sets it (when unset) for a ``file:`` store only.
"""
from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import pandas as pd

from clo.tracking.callback import TrackingCallback
from clo.tracking.record import TrackedRun

log = logging.getLogger("clo")
BATCH = 100  # MLflow's limit of params per log_batch call
PARAM_CHARS = 6000  # MLflow's limit on a param value


def flat_params(config: dict) -> dict[str, str]:
    """Dotted key -> value text of every leaf of ``config``."""
    row = pd.json_normalize(config, sep=".").iloc[0].to_dict() if config else {}
    return {k: str(v)[:PARAM_CHARS] for k, v in row.items()}


def experiment_id(client, name: str) -> str:
    """The id of experiment ``name``, created if absent (parallel jobs may race to create it)."""
    from mlflow.exceptions import MlflowException

    found = client.get_experiment_by_name(name)
    if found is None:
        try:
            return client.create_experiment(name)
        except MlflowException:
            found = client.get_experiment_by_name(name)
    return found.experiment_id


class MlflowCallback(TrackingCallback):
    library, option = "mlflow", "mlflow"

    def __init__(self, tracking_uri: str | None = None, experiment: str | None = None) -> None:
        super().__init__()
        self.tracking_uri, self.experiment = tracking_uri, experiment

    def log_run(self, run: TrackedRun, config: dict, root: Path) -> None:
        uri = self.tracking_uri or (root / "mlruns").resolve().as_uri()
        if uri.startswith("file:"):
            os.environ.setdefault("MLFLOW_ALLOW_FILE_STORE", "true")
        from mlflow.entities import Metric, Param
        from mlflow.tracking import MlflowClient

        client = MlflowClient(tracking_uri=uri)
        exp = experiment_id(client, self.experiment or run.tags.get("experiment") or "clo")
        if client.search_runs([exp], filter_string=f"tags.`clo.key` = '{run.key}'", max_results=1):
            log.info("tracking: %s is already in %s (key %s)", run.run_dir, uri, run.key)
            return
        tags = {f"clo.{k}": v for k, v in run.tags.items()}
        tags.update({"clo.key": run.key, "clo.run_dir": str(run.run_dir),
                     **{f"clo.{k}": str(v) for k, v in run.summary.items() if isinstance(v, str)}})
        rid = client.create_run(exp, run_name=run.name, tags=tags).info.run_id
        try:
            now = int(time.time() * 1000)
            metrics = [Metric(k, float(v), now, g) for g, ms in run.generations for k, v in ms.items()]
            metrics += [Metric(k, float(v), now, 0) for k, v in run.summary.items() if isinstance(v, (int, float))]
            params = [Param(k, v) for k, v in flat_params(config).items()]
            for i in range(0, max(len(params), len(metrics)), BATCH):
                client.log_batch(rid, metrics=metrics[i:i + BATCH], params=params[i:i + BATCH])
            client.log_dict(rid, config, "config.json")
            if run.selected_policy is not None:
                client.log_artifacts(rid, str(run.selected_policy), "selected_policy")
            for path in run.videos:
                client.log_artifact(rid, str(path), str(Path("videos") / path.relative_to(run.run_dir).parent))
        except BaseException:
            client.set_terminated(rid, "FAILED")
            raise
        client.set_terminated(rid, "FINISHED" if run.summary.get("status") == "done" else "FAILED")
        log.info("tracking: logged %s to MLflow (%s, run %s)", run.run_dir, uri, rid)
