"""Checks a composed config before any simulation, with messages that say how to fix it."""
from __future__ import annotations

from pathlib import Path

from clo.obs.schema import ABLATIONS
from clo.sim.registry import TASKS, config_name


class ConfigError(ValueError):
    pass


def validate(cfg) -> None:
    if cfg.task.name not in TASKS:
        raise ConfigError(f"task.name={cfg.task.name!r} is not a known task; known: "
                          + ", ".join(f"{n} (task={config_name(n)})" for n in sorted(TASKS)))
    if cfg.obs.option not in ABLATIONS:
        raise ConfigError(f"obs.option={cfg.obs.option!r} is unknown; choose obs= one of {', '.join(ABLATIONS)}")
    if cfg.ref.name not in ("none", "initial4", "best4"):
        raise ConfigError(f"ref.name={cfg.ref.name!r} is unknown; choose ref=none|initial4|best4")
    if cfg.ref.name != "none" and not cfg.ref.archive:
        raise ConfigError(f"ref={cfg.ref.name} needs ref.archive (a directory)")
    if cfg.model.backend not in ("synth", "litellm"):
        raise ConfigError(f"model.backend={cfg.model.backend!r} is unknown; use synth or litellm")
    if cfg.method.name not in ("iterative", "online", "evaluate"):
        raise ConfigError(f"method={cfg.method.name!r} is not available; choose method=iterative|online|evaluate")
    if cfg.method.name == "online":
        if cfg.model.backend != "litellm":
            raise ConfigError("method=online needs a language model that acts during the episode; choose an LLM "
                              "with model=openai|anthropic|gemini|ollama|openai_compatible (model=synth writes "
                              "policy code and cannot act online)")
        if cfg.ref.name != "none":
            raise ConfigError("method=online acts without references; use ref=none (archives are for method=iterative)")
        if cfg.split.test < 1:
            raise ConfigError("method=online runs the Test cases: split.test must be >= 1")
        if cfg.method.max_actions_per_call < 1 or cfg.method.calls_per_episode < 1:
            raise ConfigError("method.max_actions_per_call and method.calls_per_episode must be >= 1")
    if cfg.method.name == "evaluate":
        if not cfg.policy:
            raise ConfigError("method=evaluate needs policy=DIR, a folder with policy.py defining class Policy")
        if not (Path(cfg.policy) / "policy.py").is_file():
            raise ConfigError(f"policy={cfg.policy}: no policy.py in that folder")
        if cfg.split_name not in ("train", "val", "test"):
            raise ConfigError(f"split_name={cfg.split_name!r}; choose train, val or test")
    if cfg.split.train < 1 and cfg.method.name in ("iterative", "online"):
        raise ConfigError("split.train must be >= 1: the Train cases are also the demonstrations")
    for name in ("train", "val", "test"):
        if getattr(cfg.split, name) < 0:
            raise ConfigError(f"split.{name} must be >= 0")
    if cfg.budget.generations < 1:
        raise ConfigError("budget.generations must be >= 1")
    if cfg.runtime.workers < 1:
        raise ConfigError("runtime.workers must be >= 1")
