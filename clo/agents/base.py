"""The narrow interface between the method and a coding agent."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from clo.method.workspace import Workspace


@dataclass
class AgentTurn:
    """What one agent session did: usage for results rows, and its transcript entries."""

    llm_calls: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0
    transcript: list[dict] = field(default_factory=list)
    references_used: list[str] = field(default_factory=list)


class CodingAgent(Protocol):
    name: str

    def initial(self, ws: Workspace) -> AgentTurn:
        """Write the first policy into ``ws.policy_dir`` from demos and interface (+ archive)."""

    def improve(self, ws: Workspace) -> AgentTurn:
        """Revise ``ws.policy_dir`` (the best candidate so far) from its Train feedback."""

    def repair(self, ws: Workspace) -> AgentTurn:
        """Fix ``ws.policy_dir`` after its Train execution raised; it reruns on the same cases."""


def make_agent(model_cfg, seed: int, budget=None, sandbox: str = "auto") -> CodingAgent:
    if model_cfg.backend == "synth":
        from clo.agents.synth.agent import SynthAgent
        return SynthAgent(seed=seed)
    if model_cfg.backend == "litellm":
        from clo.agents.llm import LLMCodingAgent
        return LLMCodingAgent(model_cfg, seed=seed, budget=budget, sandbox=sandbox)
    raise ValueError(f"model.backend={model_cfg.backend!r} is unknown; use synth or litellm")
