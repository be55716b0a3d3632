"""The `clo` entry point: one Hydra app for every method, task and condition."""
from __future__ import annotations

import json
import logging
import os
import shutil
import sys
import traceback
from pathlib import Path

log = logging.getLogger("clo")


class ResumeError(RuntimeError):
    pass


def run_job(cfg, run_dir: Path, original_cwd: Path) -> dict:
    """One job in ``run_dir``: validate, build what is missing, run the method, record the outcome."""
    from clo.archive_build import ensure_archive
    from clo.method.setup import make_context
    from clo.results import atomic_write_text, config_digest, read_run_json
    from clo.validate import validate

    validate(cfg)
    if cfg.method.name in ("iterative", "online"):
        from clo.llm import check_credentials  # fails before any simulation; never imports litellm
        check_credentials(cfg.model)
    digest = config_digest(cfg)
    previous = read_run_json(run_dir)
    if previous and cfg.resume:
        if previous.get("config_digest") != digest:
            raise ResumeError(f"{run_dir} holds a run of a different config (digest {previous.get('config_digest')}, "
                              f"now {digest}); choose another run directory or pass resume=false to start it over")
        if previous.get("status") == "done":
            log.info("already done, skipped: %s", run_dir)
            return {k: previous.get(k) for k in ("outcome", "selected_generation", "first_executable_generation",
                                                 "test_successes", "test_episodes")}
    elif previous:  # resume=false: start over
        for sub in ("generations", "workspace", "selected", "test", "scratch"):
            shutil.rmtree(run_dir / sub, ignore_errors=True)
        (run_dir / "results.parquet").unlink(missing_ok=True)
    if cfg.method.name == "iterative" and cfg.ref.name != "none":
        ensure_archive(cfg, original_cwd)
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        ctx = make_context(cfg, run_dir, run_dir.name, digest, original_cwd)
    except BaseException as exc:  # e.g. no demo could be recorded: say so in run.json, not "running"
        log.error("run set-up failed: %s: %s", type(exc).__name__, exc)
        if (run_dir / "run.json").exists():
            info = read_run_json(run_dir)
            info.update(status="failed", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
            atomic_write_text(run_dir / "run.json", json.dumps(info, indent=1, default=str))
        raise
    try:
        if cfg.method.name == "iterative":
            from clo.method.iterative import run_iterative
            summary = run_iterative(ctx)
        elif cfg.method.name == "online":
            from clo.method.online import run_online
            summary = run_online(ctx)
        else:
            from clo.method.evaluate import run_evaluate
            summary = run_evaluate(ctx)
    except BaseException as exc:
        ctx.recorder.finish("failed", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
        raise
    finally:
        ctx.evaluator.close()
    ctx.recorder.finish("done", **summary)
    log.info("run directory: %s", run_dir)
    log.info("summary: %s", summary)
    return summary


def run(cfg) -> dict:
    """The Hydra task function (one call per job)."""
    from hydra.core.hydra_config import HydraConfig

    hc = HydraConfig.get()
    cap_workers(cfg, int(hc.launcher.get("n_jobs", 1) or 1))
    return run_job(cfg, Path(hc.runtime.output_dir), Path(hc.runtime.cwd))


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
