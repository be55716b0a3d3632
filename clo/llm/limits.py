"""Per-session limits, checked before every request: wall clock, API calls, cost (with the next
call's upper bound). One :class:`SessionLimits` = one agent session. Across a sweep:
:class:`SweepLedger` (``budget.sweep_cost_usd``), checked before each new session."""
from __future__ import annotations

import fcntl
import json
import logging
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

from clo.errors import ConfigError
from clo.llm.errors import SessionStopped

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


#: a run's outcome (run.json) when ``budget.sweep_cost_usd`` stopped it before it finished
SWEEP_BUDGET_EXHAUSTED = "sweep_budget_exhausted"


class SweepBudgetExhausted(SessionStopped):
    """The sweep has spent ``budget.sweep_cost_usd``: no new agent session starts, in any of its jobs."""

    def __init__(self, reason: str):
        super().__init__(reason, "sweep_budget")

    @property
    def fatal(self) -> bool:
        return True


class SweepLedger:
    """What all jobs of a sweep spent: ``path`` is an append-only JSON-lines file, one line per
    answered LLM call, written and read under an ``fcntl`` lock (safe for parallel jobs on one
    filesystem: joblib, submitit). ``cap`` (USD, None: none) is ``budget.sweep_cost_usd``."""

    def __init__(self, path: Optional[str], cap: Optional[float]):
        self.path = Path(path) if path else None
        self.cap = None if cap is None else float(cap)
        if self.cap is not None and self.path is None:
            raise ConfigError("budget.sweep_cost_usd needs budget.sweep_ledger (a file shared by the sweep's "
                              "jobs); outside the clo app, set it yourself")

    @classmethod
    def of(cls, budget: Any) -> "SweepLedger":
        return cls(getattr(budget, "sweep_ledger", None), getattr(budget, "sweep_cost_usd", None))

    @contextmanager
    def _open(self, mode: str, lock: int):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open(mode) as f:
            fcntl.flock(f, lock)
            try:
                yield f
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)

    def spent(self) -> float:
        """USD charged so far by every job of the sweep."""
        if self.path is None or not self.path.exists():
            return 0.0
        with self._open("r", fcntl.LOCK_SH) as f:
            return sum(float(json.loads(line).get("cost_usd", 0.0)) for line in f if line.strip())

    def charge(self, cost_usd: float, **where: Any) -> None:
        """Append one answered call's cost (nothing without a cap: no ledger is kept then)."""
        if self.cap is None:
            return
        line = json.dumps({"time": time.time(), "cost_usd": float(cost_usd), **where}, default=str)
        with self._open("a", fcntl.LOCK_EX) as f:
            f.write(line + "\n")
            f.flush()

    def check(self) -> None:
        """Raise :class:`SweepBudgetExhausted` when the sweep has spent its cap."""
        if self.cap is None:
            return
        spent = self.spent()
        if spent >= self.cap:
            raise SweepBudgetExhausted(
                f"the sweep has spent ${spent:.4f} of budget.sweep_cost_usd=${self.cap:.4f} ({self.path}): "
                "no new agent session starts. Raise budget.sweep_cost_usd and rerun the same command to resume "
                "the stopped runs")
