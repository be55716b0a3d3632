"""method=bc: robomimic's BC-Transformer as Table I's learned baseline, measured on clo's cases.

The run records the scripted expert's demos on its Train cases (the same cases, and so the same
demonstrations, as an iterative run of that replicate) with the policy cameras at every step,
trains robomimic's BC-Transformer on them (``clo.bc.train``; resumable per epoch), freezes the
last checkpoint into a policy package (``clo/bc/policy_package``: a ``policy.py`` that loads it)
and evaluates that package on the Test cases through the same sandboxed runtime as written code:
a child process with the policy API, no simulator access, and timeouts. Validation plays no part
(the recipe trains a fixed schedule; nothing is selected). run.json ``bc`` keeps the schedule,
training time, epochs and parameter count.
"""
from __future__ import annotations

import dataclasses
import logging
import os
import shutil
from pathlib import Path

from rich.progress import Progress

from clo.config import BCMethodConfig
from clo.demos.hdf5 import record_demos, replaced_cases
from clo.job.records import POLICY_SELECTED
from clo.method import feedback
from clo.method.setup import RunContext
from clo.runtime.sandbox import SandboxConfig

log = logging.getLogger(__name__)
PACKAGE_FILES = Path(__file__).resolve().parents[1] / "bc" / "policy_package"
GENERATION = 1  # the one frozen policy's generation column
TRAINING_KEYS = ("epochs", "steps_per_epoch", "batch_size", "image_size", "context_length", "backbone",
                 "embed_dim", "num_layers", "num_heads", "lr", "device", "num_data_workers")


def schedule_of(method: BCMethodConfig) -> dict:
    """The training schedule ``clo.bc.train.train_bc`` runs, with its name."""
    return {"name": method.schedule, **{k: getattr(method, k) for k in TRAINING_KEYS}}


def record_bc_demos(ctx: RunContext, method: BCMethodConfig) -> Path:
    """The Train demos with the policy cameras at every step (resumes: valid demos are kept)."""
    path, obs = ctx.run_dir / "demos" / "demos_bc.hdf5", ctx.cfg.obs
    train = ctx.cases["train"]
    with Progress(disable=not ctx.cfg.runtime.progress) as bar:
        tid = bar.add_task("demos (scripted expert, cameras every step)", total=len(train))
        records = record_demos(ctx.evaluator.env(train[0]), train, path, seed_base=ctx.cfg.seed_base,
                               builder_kw={"height": obs.height, "width": obs.width},
                               progress=lambda: bar.advance(tid), camera_fields=tuple(method.cameras))
    ctx.cases["train"] = [r.case for r in records]
    ctx.recorder.write_run_json(replaced_cases=replaced_cases(records))
    return path


def freeze_package(ctx: RunContext, checkpoint: Path, method: BCMethodConfig) -> Path:
    """``selected/policy``: the policy file and the frozen checkpoint (which holds the model's config)."""
    pkg = ctx.run_dir / "selected" / "policy"
    shutil.rmtree(pkg, ignore_errors=True)
    pkg.mkdir(parents=True)
    shutil.copy2(PACKAGE_FILES / "policy.py", pkg / "policy.py")
    try:  # the checkpoint is tens of MB (GBs on the full schedule): a second name, not a copy
        os.link(checkpoint, pkg / "checkpoint.pth")
    except OSError:
        shutil.copy2(checkpoint, pkg / "checkpoint.pth")
    return pkg


def policy_sandbox(ctx: RunContext, method: BCMethodConfig) -> SandboxConfig:
    """The run's sandbox settings with the limits a torch policy process needs."""
    runtime = dataclasses.replace(
        ctx.cfg.runtime, memory_mb=max(ctx.cfg.runtime.memory_mb, method.policy_memory_mb),
        init_timeout_s=max(ctx.cfg.runtime.init_timeout_s, method.policy_init_timeout_s),
        step_timeout_s=max(ctx.cfg.runtime.step_timeout_s, method.policy_step_timeout_s))
    return SandboxConfig.from_runtime(runtime)


def run_bc(ctx: RunContext) -> dict:
    """The method's entry point (``method=bc``): demos, training, freeze, Test."""
    from clo.bc.train import train_bc  # torch and robomimic load only for this method

    method, rec = ctx.cfg.method, ctx.recorder
    dataset, schedule = record_bc_demos(ctx, method), schedule_of(method)
    trained = train_bc(dataset, ctx.run_dir / "bc", schedule, list(method.cameras),
                       list(method.low_dim), seed=ctx.cfg.seed + ctx.cfg.replicate, progress=ctx.cfg.runtime.progress,
                       keep_checkpoints=method.keep_checkpoints)
    rec.write_run_json(model_id="BC-Transformer (robomimic)", bc={
        "schedule": schedule, "train_s": trained["train_s"], "epochs": trained["epochs"],
        "parameters": trained["parameters"], "demos": len(ctx.cases["train"]),
        "checkpoint": str(Path(trained["checkpoint"]).relative_to(ctx.run_dir))})
    pkg = freeze_package(ctx, Path(trained["checkpoint"]), method)
    if not rec.has(GENERATION, "test"):  # else evaluated before an interruption
        ctx.evaluator.sandbox = policy_sandbox(ctx, method)  # before the first episode (and worker pool)
        results = ctx.evaluate(pkg, "test", "test (BC-Transformer)", ctx.run_dir / "test" / "videos")
        feedback.write_episodes(ctx.run_dir / "test" / "episodes.json", results)
        rec.add(GENERATION, "test", results, None, attempt=1, executable=any(r.executed for r in results))
    rec.flush(selected=GENERATION, first_executable=GENERATION)
    test = [r for r in rec.rows if r["split"] == "test" and r["generation"] == GENERATION]
    return {"outcome": POLICY_SELECTED, "selected_generation": GENERATION, "first_executable_generation": GENERATION,
            "test_successes": sum(bool(r["success"]) for r in test), "test_episodes": len(test),
            "train_s": trained["train_s"], "parameters": trained["parameters"]}
