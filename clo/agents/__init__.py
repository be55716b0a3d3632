"""Coding agents: ``synth`` (the embedded synthesizer), ``replay`` (the open-loop difficulty probe,
not a model) and ``tools`` (the LLM tool loop).

An agent is built from its ``agent=`` option (``conf/agent/``): ``_target_`` names the class, the
option's typed fields are its constructor's options, and ``build_agent`` adds the runtime pieces
(model config, seed, session budget, sandbox backend) that the class's constructor names.
"""
from __future__ import annotations

import inspect
from typing import Any

from hydra.utils import get_class, instantiate

from clo.protocols import CodingAgent


def build_agent(agent_cfg: Any, **runtime: Any) -> CodingAgent:
    """``hydra.utils.instantiate(agent_cfg)`` plus those of ``runtime`` (``model``, ``seed``,
    ``budget``, ``sandbox``) that the agent's constructor takes, passed as they are."""
    accepted = inspect.signature(get_class(agent_cfg._target_)).parameters
    make = instantiate(agent_cfg, _partial_=True)
    return make(**{name: value for name, value in runtime.items() if name in accepted})
