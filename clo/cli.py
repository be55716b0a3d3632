"""The `clo` entry point: one Hydra app for every method, task and condition (the only place
that needs a running Hydra app; the job itself runs in :func:`clo.job.runner.run_job`)."""
from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

log = logging.getLogger("clo")


def run(cfg) -> dict:
    """The Hydra task function (one call per job): missing archives are built before set-up."""
    from hydra.core.hydra_config import HydraConfig

    from clo.archive.build import ensure_archive, reads_archive
    from clo.job.runner import run_job

    hc = HydraConfig.get()
    cap_workers(cfg, int(hc.launcher.get("n_jobs", 1) or 1))
    cwd = Path(hc.runtime.cwd)

    def build_missing_archives(job) -> None:
        if reads_archive(job):
            ensure_archive(cfg, cwd)

    return run_job(cfg, Path(hc.runtime.output_dir), cwd, prepare=build_missing_archives)


def cap_workers(cfg, parallel_jobs: int) -> None:
    """Evaluation workers x jobs running side by side on this machine never exceed its cores."""
    from omegaconf import open_dict

    cores = os.cpu_count() or 1
    allowed = max(1, cores // max(1, parallel_jobs))
    if cfg.runtime.workers > allowed:
        log.info("runtime.workers=%d with %d parallel job(s) on %d cores: using %d", cfg.runtime.workers,
                 parallel_jobs, cores, allowed)
        with open_dict(cfg):
            cfg.runtime.workers = allowed


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import hydra

    from clo.config import CONF_DIR, register_configs

    register_configs()
    app = hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")(run)
    app()


if __name__ == "__main__":
    sys.exit(main())
