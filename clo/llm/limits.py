"""Per-session limits, checked before every request: wall clock, API calls, cost (with the next
call's upper bound). One :class:`SessionLimits` = one agent session."""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any, Callable, Optional

log = logging.getLogger(__name__)


@dataclass
class Usage:
    """What a session has spent so far."""

    calls: int = 0               # requests sent (or served from the replay cache), retries included
    completions: int = 0         # requests that returned an answer
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0

    def add(self, prompt_tokens: int, completion_tokens: int, cost_usd: float) -> None:
        """Account one answer."""
        self.completions += 1
        self.prompt_tokens += prompt_tokens
        self.completion_tokens += completion_tokens
        self.cost_usd += cost_usd

    def totals(self) -> dict:
        return {"calls": self.calls, "completions": self.completions, "prompt_tokens": self.prompt_tokens,
                "completion_tokens": self.completion_tokens, "cost_usd": round(self.cost_usd, 8)}


class SessionLimits:
    """``budget`` (``BudgetConfig`` or alike): ``wall_clock_s``, ``api_calls``, ``cost_usd``."""

    def __init__(self, budget: Any, model: str, clock: Callable[[], float] = time.monotonic):
        self.wall_clock_s = float(_number(budget, "wall_clock_s", 1800.0))
        self.max_calls = int(_number(budget, "api_calls", 80))
        self.cost_cap = float(_number(budget, "cost_usd", float("inf")))
        self.model = model
        self._clock = clock
        self.started = clock()
        self._warned_cost = False

    @property
    def elapsed_s(self) -> float:
        return self._clock() - self.started

    @property
    def remaining_s(self) -> float:
        return self.wall_clock_s - self.elapsed_s

    def violation(self, usage: Usage, estimate: Optional[float]) -> Optional[tuple[str, str]]:
        """``(reason, kind)`` of the first limit the next request (costing up to ``estimate``) breaks."""
        if self.elapsed_s >= self.wall_clock_s:
            return (f"wall-clock limit reached: {self.elapsed_s:.0f} s of {self.wall_clock_s:.0f} s "
                    "for this agent session (budget.wall_clock_s)", "wall_clock")
        if usage.calls >= self.max_calls:
            return (f"API-call limit reached: {usage.calls} of {self.max_calls} calls for "
                    "this agent session (budget.api_calls)", "api_calls")
        if estimate is not None and usage.cost_usd + estimate > self.cost_cap:
            return (f"cost cap: ${usage.cost_usd:.4f} spent, the next call may cost up to "
                    f"${estimate:.4f}, cap ${self.cost_cap:.4f} for this agent session "
                    "(budget.cost_usd)", "cost_cap")
        if estimate is None and self.cost_cap != float("inf") and not self._warned_cost:
            self._warned_cost = True
            log.warning("no price known for %s: the cost cap cannot be enforced (set "
                        "model.client.input_cost_per_token / output_cost_per_token)", self.model)
        return None


def _number(cfg: Any, name: str, default: float) -> float:
    value = getattr(cfg, name, None)
    return default if value is None else value
