"""Hydra callback: build missing archives once, before a sweep's jobs start."""
from __future__ import annotations

import logging
from pathlib import Path

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from clo import archive

log = logging.getLogger(__name__)


def swept_values(config: DictConfig, key: str) -> set[str]:
    """Values a sweep assigns to ``key`` (from command-line overrides or hydra.sweeper.params),
    read with Hydra's own override parser."""
    lines = list(config.hydra.overrides.task)
    params = config.hydra.sweeper.get("params") or {}
    lines += [f"{k}={v}" for k, v in params.items()]
    values = set()
    for override in OverridesParser.create().parse_overrides(lines):
        if override.key_or_group == key:
            values |= {str(v) for v in override.sweep_string_iterator()} if override.is_sweep_override() \
                else {str(override.value())}
    return values


class ArchiveCallback(Callback):
    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        if not (swept_values(config, "ref") | {config.ref.name}) & set(archive.KINDS):
            return
        from hydra.core.hydra_config import HydraConfig

        from clo.archive.build import ensure_archive
        from clo.config import job_config
        from clo.job.validate import validate

        HydraConfig.instance().set_config(config)  # presets derive paths from ${hydra:sweep.dir}
        job = job_config(config)
        if not job.method.reads_references:
            return
        validate(job)
        from clo.llm.limits import SweepBudgetExhausted

        for replicate in sorted(int(r) for r in swept_values(config, "replicate") or {config.replicate}):
            cfg = config.copy()
            cfg.replicate = replicate  # archive_dir and the cases follow the replicate
            try:
                ensure_archive(cfg, Path(config.hydra.runtime.cwd))
            except SweepBudgetExhausted as exc:  # the jobs that need the archive each record the stop
                log.warning("archive building stopped: %s", exc.reason)
                return
