"""``run_job``: one job in its run directory, from a composed config, with no Hydra app needed.

The CLI (``clo/cli.py``, the only Hydra entry point) and the archive builder (``clo.archive.build``)
both call it. The job's method is the function its config names (``method._target_``).
"""
from __future__ import annotations

import json
import logging
import shutil
import traceback
from collections.abc import Callable
from pathlib import Path

from hydra.utils import get_method
from omegaconf import DictConfig

from clo.config import CloConfig, job_config
from clo.errors import UserError, is_user_error
from clo.job.records import (CONFIG_FILE, RunRecorder, atomic_write_text, config_changes, digest_of,
                              digested_config, read_run_json)
from clo.job.validate import validate
from clo.llm.limits import SWEEP_BUDGET_EXHAUSTED, SweepBudgetExhausted, SweepLedger
from clo.method.setup import RunContext, identity, make_context

log = logging.getLogger("clo")
#: what a finished run returns when it is run again (from its run.json)
SUMMARY_KEYS = ("outcome", "selected_generation", "first_executable_generation", "test_successes", "test_episodes")
#: what a run started over (resume=false) loses
STARTED_OVER = ("generations", "workspace", "selected", "test", "scratch", "episodes")


class ResumeError(UserError, RuntimeError):
    """A run directory holds a run of another config, and ``resume=true`` would mix them."""


def run_job(cfg: DictConfig, run_dir: Path, original_cwd: Path,
            prepare: Callable[[CloConfig], None] | None = None) -> dict:
    """One job in ``run_dir``: check the config, resume or start over, ``prepare`` (the CLI builds
    missing archives there), set up, run the method and record its outcome in run.json."""
    job = job_config(cfg)
    validate(job)
    if job.method.uses_model:
        from clo.llm import check_credentials  # fails before any simulation; never imports litellm
        check_credentials(job.model)
    config = digested_config(cfg)
    digest = digest_of(config)
    finished = resume_point(run_dir, digest, job.resume, config)
    if finished is not None:
        return finished
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        if spends_on_llm(job):
            SweepLedger.of(job.budget).check()  # a job of a sweep that has spent its cap starts nothing
        if prepare is not None:
            prepare(job)
    except SweepBudgetExhausted as exc:
        return stopped_by_sweep_budget(RunRecorder(run_dir, identity(job, run_dir.name),
                                                   {"config_digest": digest}, resume=job.resume), exc)
    atomic_write_text(run_dir / CONFIG_FILE, json.dumps(config, indent=1, sort_keys=True))
    ctx = set_up(job, run_dir, digest, original_cwd)
    try:
        summary = get_method(job.method._target_)(ctx)
    except SweepBudgetExhausted as exc:
        return stopped_by_sweep_budget(ctx.recorder, exc)
    except BaseException as exc:
        ctx.recorder.finish("failed", **failure(exc))
        raise
    finally:
        ctx.evaluator.close()
    ctx.recorder.finish("done", **summary)
    return summary


def failure(exc: BaseException) -> dict:
    """run.json's record of a failed run: a user error's message as the person saw it, else the
    exception and its traceback."""
    if is_user_error(exc):
        return {"error": str(exc)}
    return {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}


def spends_on_llm(job: CloConfig) -> bool:
    """Whether this job's agent sessions send requests to an LLM (and so charge the sweep's ledger)."""
    return job.method.uses_model and job.model.backend == "litellm" and not job.model.replay


def stopped_by_sweep_budget(recorder: RunRecorder, exc: SweepBudgetExhausted) -> dict:
    """End a run that ``budget.sweep_cost_usd`` stopped: run.json ``status: stopped``, ``outcome:
    sweep_budget_exhausted`` (the analysis lists it; rerunning with a higher cap resumes it)."""
    log.warning("stopped: %s", exc.reason)
    summary = {"outcome": SWEEP_BUDGET_EXHAUSTED, "outcome_reason": exc.reason}
    recorder.finish("stopped", **summary)
    return summary


def resume_point(run_dir: Path, digest: str, resume: bool, config: dict | None = None) -> dict | None:
    """The summary of a finished run of the same config (then nothing runs), else None. A run of
    another config in ``run_dir`` is an error under ``resume=true`` that names the settings that
    differ from ``config`` (where the run kept its own); ``resume=false`` clears it."""
    previous = read_run_json(run_dir)
    if previous and resume:
        if previous.get("config_digest") != digest:
            raise ResumeError(_different_config(run_dir, previous.get("config_digest"), digest, config))
        if previous.get("status") == "done":
            log.info("already done, skipped: %s", run_dir)
            return {k: previous.get(k) for k in SUMMARY_KEYS}
    elif previous:  # resume=false: start over
        for sub in STARTED_OVER:
            shutil.rmtree(run_dir / sub, ignore_errors=True)
        (run_dir / "results.parquet").unlink(missing_ok=True)
    return None


def _different_config(run_dir: Path, old_digest: str | None, digest: str, config: dict | None) -> str:
    kept = run_dir / CONFIG_FILE
    changes = config_changes(json.loads(kept.read_text()), config) if kept.exists() and config is not None else []
    what = (f": {'; '.join(changes[:8])}{f' (and {len(changes) - 8} more)' if len(changes) > 8 else ''}"
            f". To resume it, pass its values back as overrides" if changes else
            " (it predates config.json, so the settings that differ cannot be named)")
    return (f"{run_dir} holds a run of a different config (digest {old_digest}, now {digest}){what}; "
            f"or choose another run directory, or pass resume=false to start it over")


def set_up(job: CloConfig, run_dir: Path, digest: str, original_cwd: Path) -> RunContext:
    """``make_context``; a set-up that fails (e.g. no demo could be recorded) says so in run.json."""
    try:
        return make_context(job, run_dir, run_dir.name, digest, original_cwd)
    except BaseException as exc:
        if not is_user_error(exc):  # a user's is shown by whoever called (the CLI: alone)
            log.error("run set-up failed: %s: %s", type(exc).__name__, exc)
        if (run_dir / "run.json").exists():
            info = read_run_json(run_dir)
            info.update(status="failed", **failure(exc))
            atomic_write_text(run_dir / "run.json", json.dumps(info, indent=1, default=str))
        raise
