"""Opt-in experiment tracking of finished runs: Hydra callbacks that log a run directory to W&B
(``+tracking=wandb``, offline by default) or MLflow (``+tracking=mlflow``, a local file store by
default), after the job ends. What they log is read from the run directory by :func:`read_run`
(``record.py``); the libraries are imported only when a callback runs (``pip install -e '.[tracking]'`` in clo's checkout).
"""
from clo.tracking.record import TrackedRun, read_run

__all__ = ["TrackedRun", "read_run"]
