"""The Hydra callback both trackers share: after each job ends, read its run directory and log it.

A tracker's failure never fails the job (Hydra turns a callback's exception into a warning); a
missing library is a configuration error, raised when Hydra creates the callback, before any job.
"""
from __future__ import annotations

import importlib.util
import logging
from pathlib import Path

from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf, open_dict

from clo.tracking.record import TrackedRun, read_run

log = logging.getLogger("clo")


def composed_config(config: DictConfig) -> dict:
    """The job's composed config, resolved, without Hydra's own node."""
    cfg = config.copy()
    with open_dict(cfg):
        cfg.pop("hydra", None)
    return OmegaConf.to_container(cfg, resolve=True)


def tracking_root(config: DictConfig) -> Path:
    """Where a tracker keeps its files by default: the sweep directory of a multirun (one place for
    all its jobs), else the run directory."""
    hydra = config.hydra
    where = hydra.sweep.dir if hydra.mode == RunMode.MULTIRUN else hydra.runtime.output_dir
    return Path(hydra.runtime.cwd) / where


class TrackingCallback(Callback):
    """Subclasses name their ``library`` and implement :meth:`log_run`."""

    library = ""
    option = ""  # the +tracking= option that selects it

    def __init__(self) -> None:
        if importlib.util.find_spec(self.library) is None:
            raise ImportError(f"+tracking={self.option} needs the {self.library} package, which is not installed: "
                              f"pip install -e '.[tracking]' (or drop +tracking={self.option})")

    def on_job_end(self, config: DictConfig, job_return=None, **kwargs) -> None:
        run_dir = Path(config.hydra.runtime.output_dir)
        run = read_run(run_dir)
        if run is None:
            log.warning("tracking: %s has no run.json (the job stopped before its run started); nothing logged",
                        run_dir)
            return
        self.log_run(run, composed_config(config), tracking_root(config))

    def log_run(self, run: TrackedRun, config: dict, root: Path) -> None:
        raise NotImplementedError
