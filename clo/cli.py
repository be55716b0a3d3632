"""The `clo` entry point: one Hydra app for every method, task and condition."""
from __future__ import annotations

import logging
import os
import sys
import traceback
from pathlib import Path

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
log = logging.getLogger("clo")


def run_job(cfg, run_dir: Path, original_cwd: Path) -> dict:
    """One job in ``run_dir``: validate, build what is missing, run the method, record the outcome."""
    from omegaconf import OmegaConf

    from clo.archive_build import ensure_archive
    from clo.method.setup import make_context
    from clo.results import config_digest
    from clo.validate import validate

    validate(cfg)
    if cfg.method.name == "iterative" and cfg.ref.name != "none":
        ensure_archive(cfg, original_cwd)
    run_dir.mkdir(parents=True, exist_ok=True)
    ctx = make_context(cfg, run_dir, run_dir.name, config_digest(OmegaConf.to_yaml(cfg)), original_cwd)
    try:
        if cfg.method.name == "iterative":
            from clo.method.iterative import run_iterative
            summary = run_iterative(ctx)
        else:
            from clo.method.evaluate import run_evaluate
            summary = run_evaluate(ctx)
    except BaseException as exc:
        ctx.recorder.finish("failed", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
        raise
    ctx.recorder.finish("done", **summary)
    log.info("run directory: %s", run_dir)
    log.info("summary: %s", summary)
    return summary


def run(cfg) -> dict:
    """The Hydra task function (one call per job)."""
    from hydra.core.hydra_config import HydraConfig

    hc = HydraConfig.get()
    return run_job(cfg, Path(hc.runtime.output_dir), Path(hc.runtime.cwd))


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import hydra

    from clo.config import register_configs

    register_configs()
    app = hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")(run)
    app()


if __name__ == "__main__":
    sys.exit(main())
