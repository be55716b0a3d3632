"""One assistant answer as a plain OpenAI-style message dict, with its usage and cost."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional


@dataclass
class Completion:
    message: dict
    finish_reason: Optional[str]
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0
    latency_s: float = 0.0
    cached: bool = False
    cost_known: bool = True      # False: no price known, cost_usd is 0
    #: what the provider says answered: its resolved ``model`` and ``system_fingerprint`` (where sent)
    provenance: dict = field(default_factory=dict)

    @property
    def content(self) -> str:
        return self.message.get("content") or ""

    @property
    def tool_calls(self) -> list[dict]:
        return self.message.get("tool_calls") or []

    def cache_entry(self) -> dict:
        """What the response cache stores for this answer."""
        return {"message": self.message, "finish_reason": self.finish_reason, "prompt_tokens": self.prompt_tokens,
                "completion_tokens": self.completion_tokens, "cost_usd": self.cost_usd}

    @classmethod
    def from_cache(cls, entry: dict) -> "Completion":
        return cls(entry["message"], entry.get("finish_reason"), int(entry.get("prompt_tokens", 0)),
                   int(entry.get("completion_tokens", 0)), float(entry.get("cost_usd", 0.0)), 0.0, True)


def message_dict(msg: Any) -> dict:
    """litellm's response message -> {"role", "content", "tool_calls"?, "reasoning_content"?}."""
    out = {"role": "assistant", "content": getattr(msg, "content", None)}
    calls = []
    for tc in getattr(msg, "tool_calls", None) or []:
        fn = tc.function
        calls.append({"id": tc.id, "type": "function",
                      "function": {"name": fn.name, "arguments": fn.arguments or "{}"}})
    if calls:
        out["tool_calls"] = calls
    reasoning = getattr(msg, "reasoning_content", None)
    if reasoning:
        out["reasoning_content"] = reasoning
    return out


def provenance(raw: Any) -> dict:
    """The provider's resolved model name and ``system_fingerprint``, those it sent."""
    found = {"model": getattr(raw, "model", None), "system_fingerprint": getattr(raw, "system_fingerprint", None)}
    return {k: str(v) for k, v in found.items() if v}


def token_usage(raw: Any) -> tuple[int, int]:
    """(prompt, completion) tokens a litellm response reports."""
    usage = getattr(raw, "usage", None)
    return int(getattr(usage, "prompt_tokens", 0) or 0), int(getattr(usage, "completion_tokens", 0) or 0)
