"""Cross-field checks of a job's typed config, before any simulation, with messages that say how
to fix it. Each field's own checks live in its dataclass (``clo.config``); a method's requirements
(and the agent's) on the rest of the config in its ``check``."""
from __future__ import annotations

from clo.config import CloConfig, ConfigError
from clo.sim.cases import MAX_REPLICATES
from clo.sim.registry import TASKS, config_name


def validate(job: CloConfig) -> None:
    if job.task.name not in TASKS:
        raise ConfigError(f"task.name={job.task.name!r} is not a known task; known: "
                          + ", ".join(f"{n} (task={config_name(n)})" for n in sorted(TASKS)))
    if job.model.backend not in ("synth", "replay", "litellm"):
        raise ConfigError(f"model.backend={job.model.backend!r} is unknown; use synth, replay or litellm")
    if job.runtime.workers < 1:
        raise ConfigError("runtime.workers must be >= 1")
    if not 0 <= job.replicate < MAX_REPLICATES:
        raise ConfigError(f"replicate={job.replicate} is out of range; use 0 .. {MAX_REPLICATES - 1}")
    job.agent.check(job)
    job.method.check(job)
