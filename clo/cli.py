"""The `clo` entry point: one Hydra app for every method, task and condition."""
from __future__ import annotations

import logging
import os
import sys
import traceback
from pathlib import Path

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
log = logging.getLogger("clo")


def run(cfg) -> dict:
    """Run one job (called by Hydra once per job; also usable from Python with a composed cfg)."""
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    from clo.method.setup import make_context
    from clo.results import config_digest
    from clo.validate import validate

    validate(cfg)
    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    run_id = run_dir.name
    original_cwd = Path(hc.runtime.cwd)
    ctx = make_context(cfg, run_dir, run_id, config_digest(OmegaConf.to_yaml(cfg)), original_cwd)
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


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import hydra

    from clo.config import register_configs

    register_configs()
    app = hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")(run)
    app()


if __name__ == "__main__":
    sys.exit(main())
