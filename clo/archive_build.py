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

from omegaconf import OmegaConf

from clo import archive
from clo.config import CONF_DIR
from clo.sim.registry import config_name, source_tasks

log = logging.getLogger(__name__)


def archive_root(cfg, original_cwd: Path) -> Path:
    root = Path(cfg.archive_root)
    return root if root.is_absolute() else Path(original_cwd) / root


def missing_tasks(root: Path) -> list[str]:
    have = set()
    for kind in archive.KINDS:
        have_kind = set(archive.read_manifest(root / kind)["tasks"])
        have = have_kind if not have else have & have_kind
    return [t for t in source_tasks() if t not in have]


def source_config(cfg, task: str):
    """The run config of one archive-building source run, derived from ``cfg``."""
    src = cfg.copy()
    OmegaConf.set_struct(src, False)
    src.pop("hydra", None)  # the sweep-level config of a callback carries Hydra's own node
    OmegaConf.set_struct(src, True)
    return OmegaConf.merge(src, {
        "task": OmegaConf.load(CONF_DIR / "task" / f"{config_name(task)}.yaml"),
        "obs": OmegaConf.load(CONF_DIR / "obs" / "full.yaml"),
        "ref": OmegaConf.load(CONF_DIR / "ref" / "none.yaml"),
        "method": OmegaConf.load(CONF_DIR / "method" / "iterative.yaml"),
        "experiment": "archive_build", "replicate": 0, "export_archive": True,
    })


def ensure_archive(cfg, original_cwd: Path) -> None:
    root = archive_root(cfg, original_cwd)
    todo = missing_tasks(root)
    if not todo:
        return
    hint = archive.BUILD_HINT.format(tasks=",".join(config_name(t) for t in todo))
    if not cfg.archive_autobuild:
        raise archive.ArchiveMissing(
            f"ref={cfg.ref.name} reads {root}/{{initial4,best4}}, which lack {', '.join(todo)}. "
            f"Build them first with: {hint}  (or set archive_autobuild=true)")
    from clo.cli import run_job  # late: cli imports this module

    for task in todo:
        run_dir = root / "builds" / f"{time.strftime('%Y-%m-%d_%H-%M-%S')}_{task}"
        log.info("archive %s lacks %s: building it first in %s", root, task, run_dir)
        summary = run_job(source_config(cfg, task), run_dir, original_cwd)
        if (summary or {}).get("outcome") == "no_executable_policy":
            raise archive.ArchiveMissing(
                f"the archive-building source run of {task} in {run_dir} produced no executable policy, "
                f"so {root} has no {task} reference; build it with another model.")
