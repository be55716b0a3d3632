"""Hydra callbacks: build missing archives once, before a sweep's jobs start."""
from __future__ import annotations

import re
from pathlib import Path

from hydra.experimental.callback import Callback


def swept_values(config, key: str) -> set[str]:
    """Values a sweep assigns to ``key`` (from command-line overrides or hydra.sweeper.params)."""
    values = set()
    specs = [o.split("=", 1)[1] for o in config.hydra.overrides.task if o.split("=", 1)[0].lstrip("+~") == key]
    params = config.hydra.sweeper.get("params") or {}
    if key in params:
        specs.append(str(params[key]))
    for spec in specs:
        inner = re.sub(r"^\w+\((.*)\)$", r"\1", spec.strip())
        values |= {v.strip() for v in inner.split(",") if v.strip()}
    return values


class ArchiveCallback(Callback):
    def on_multirun_start(self, config, **kwargs) -> None:
        refs = swept_values(config, "ref") | {config.ref.name}
        if not refs & {"initial4", "best4"} or config.method.name != "iterative":
            return
        from hydra.core.hydra_config import HydraConfig

        from clo.archive_build import ensure_archive
        from clo.validate import validate

        HydraConfig.instance().set_config(config)  # presets derive paths from ${hydra:sweep.dir}
        validate(config)
        ensure_archive(config, Path(config.hydra.runtime.cwd))
