"""Reading ``model`` (``ModelConfig``): the provider parameters and the start-up checks.

``model.params`` holds only provider parameters, sent to litellm as they are. The client's own
options are typed fields (``model.client.*``, ``model.replay``, ``model.cache_dir``), the agent's
are in ``agent``; one of those written into ``model.params`` fails at start with a message naming
where it belongs.
"""
from __future__ import annotations

import os
from dataclasses import fields
from typing import Any

from clo.agents.config import MiniSweAgentConfig, ToolLoopAgentConfig
from clo.config import ClientConfig, ModelConfig
from clo.llm.errors import SessionStopped


def _names(schema: type) -> list[str]:
    return [f.name for f in fields(schema) if not f.name.startswith("_")]


#: options that are not provider parameters, and where they belong
MISPLACED = {**{k: f"agent.{k}" for k in _names(ToolLoopAgentConfig) + _names(MiniSweAgentConfig)},
             **{k: f"model.{k}" for k in _names(ModelConfig) if k not in ("params", "client")},
             **{k: f"model.client.{k}" for k in _names(ClientConfig)}}


def _plain(obj: Any) -> Any:
    """OmegaConf containers -> plain Python (without importing omegaconf when not needed)."""
    if type(obj).__module__.startswith("omegaconf"):
        from omegaconf import OmegaConf
        return OmegaConf.to_container(obj, resolve=True)
    return obj


def provider_params(model_cfg: Any) -> dict:
    """``model.params`` as a plain dict: what is passed to litellm.completion."""
    params = dict(_plain(getattr(model_cfg, "params", None)) or {})
    for key in params:
        if key in MISPLACED:
            raise SessionStopped(f"model.params.{key} is not a provider parameter: set {MISPLACED[key]} "
                                 "instead", "bad_request")
    return params


def check_credentials(model_cfg: Any) -> None:
    """Fail early (before any simulation) when the configured API key is missing or the params
    hold a client option.

    Does nothing for non-litellm backends; needs no key for models without ``api_key_env`` (local
    servers) and in replay mode. Never imports litellm.
    """
    if getattr(model_cfg, "backend", "") != "litellm":
        return
    name = getattr(model_cfg, "name", None) or "?"
    if not getattr(model_cfg, "model", None):
        raise SessionStopped(f"model={name}: backend litellm needs `model` "
                             "(a litellm model string such as openai/gpt-4o)", "credentials")
    provider_params(model_cfg)
    if model_cfg.replay:
        return
    env = getattr(model_cfg, "api_key_env", None)
    if env and not os.environ.get(env):
        raise SessionStopped(
            f"model={name} ({model_cfg.model}) reads its API key from the "
            f"environment variable {env}, which is not set: `export {env}=...` and run again "
            f"(or model.api_key_env=null for a server without keys, or "
            f"model.replay=true to replay a cached session)", "credentials")
