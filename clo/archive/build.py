"""Build the initial4/best4 archives on demand, before runs that read them.

A run or sweep with ``ref=initial4|best4`` needs the source tasks' implementations. When the
archive is missing and ``archive_autobuild`` is true, the source tasks are first run with the
current split, budget and model under the reference conditions (obs=full, ref=none); their
exports fill the archive. With ``archive_autobuild=false`` the run fails with the command to run.
"""
from __future__ import annotations

import logging
import time
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig

from clo import archive
from clo.config import CONF_DIR, CloConfig, register_configs
from clo.job import absolute
from clo.job.records import NO_EXECUTABLE
from clo.job.runner import run_job
from clo.llm.limits import SWEEP_BUDGET_EXHAUSTED, SweepBudgetExhausted
from clo.sim.registry import config_name, source_tasks

log = logging.getLogger(__name__)
#: the groups a source run chooses itself; every other key comes from the config that needs it
SOURCE_CONDITIONS = ("task", "obs", "ref", "method")


def reads_archive(job: CloConfig) -> bool:
    """Whether this job gives its agent an archive (then it must exist before the job starts)."""
    return job.method.reads_references and job.ref.reads_archive


def missing_tasks(root: Path) -> list[str]:
    have = set()
    for kind in archive.KINDS:
        have_kind = set(archive.read_manifest(root / kind)["tasks"])
        have = have_kind if not have else have & have_kind
    return [t for t in source_tasks() if t not in have]


def compose_root(overrides: list[str]) -> DictConfig:
    """``hydra.compose`` of the root config, inside a running Hydra app or outside one."""
    if GlobalHydra.instance().is_initialized():
        return compose(config_name="config", overrides=overrides)
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


def source_config(cfg: DictConfig, task: str) -> DictConfig:
    """The config of one archive-building source run: the root config composed with the source
    conditions (task, obs=full, ref=none, method=iterative), every other key taken from ``cfg``."""
    ledger = cfg.budget.sweep_ledger  # resolved here: compose_root replaces the Hydra config it names
    src = compose_root([f"task={config_name(task)}", "obs=full", "ref=none", "method=iterative"])
    for key in cfg:
        if key not in (*SOURCE_CONDITIONS, "hydra"):  # a sweep callback's config carries Hydra's node
            src[key] = cfg[key]
    src.merge_with({"experiment": "archive_build", "export_archive": True,  # cfg's replicate: its archive
                    "budget": {"sweep_ledger": ledger}})
    return src


def writer_overrides(cfg: DictConfig) -> str:
    """The command-line overrides that choose ``cfg``'s model and agent (its archive version's writer),
    each followed by a space: ``model=openai model.model=openai/gpt-4.1 agent=tools ``."""
    from clo.agents.config import agent_option

    parts = [f"model={cfg.model.name}"] + ([f"model.model={cfg.model.model}"] if cfg.model.get("model") else [])
    agent = agent_option(cfg.agent._target_)
    if agent and agent != cfg.model.name:
        parts.append(f"agent={agent}")
    return "".join(f"{p} " for p in parts)


def ensure_archive(cfg: DictConfig, original_cwd: Path) -> None:
    """Run the source tasks that this replicate's archive version (``archive_dir``) lacks, on this
    replicate's cases (or say how, without autobuild)."""
    root = absolute(cfg.archive_dir, original_cwd)
    todo = missing_tasks(root)
    if not todo:
        return
    hint = archive.BUILD_HINT.format(tasks=",".join(config_name(t) for t in todo), writer=writer_overrides(cfg),
                                     replicate=cfg.replicate)
    if not cfg.archive_autobuild:
        raise archive.ArchiveMissing(
            f"ref={cfg.ref.name} reads {root}/{{initial4,best4}}, which lack {', '.join(todo)}. "
            f"Build them first with: {hint}  (or set archive_autobuild=true)")
    for task in todo:
        run_dir = root / "builds" / f"{time.strftime('%Y-%m-%d_%H-%M-%S')}_{task}"
        log.info("archive %s lacks %s: building it first in %s", root, task, run_dir)
        summary = run_job(source_config(cfg, task), run_dir, original_cwd)
        if (summary or {}).get("outcome") == SWEEP_BUDGET_EXHAUSTED:
            raise SweepBudgetExhausted(summary["outcome_reason"])
        if (summary or {}).get("outcome") == NO_EXECUTABLE:
            raise archive.ArchiveMissing(
                f"the archive-building source run of {task} in {run_dir} produced no executable policy, "
                f"so {root} has no {task} reference; build it with another model.")
