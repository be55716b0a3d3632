"""Retries of transient provider errors (tenacity): exponential backoff, capped, Retry-After honoured."""
from __future__ import annotations

import itertools
from typing import Any, Callable, Optional, TypeVar

from tenacity import RetryCallState, RetryError, Retrying, retry_if_exception_type, stop_after_attempt
from tenacity import wait_exponential

from clo.llm.errors import retry_after

T = TypeVar("T")


class TransientError(Exception):
    """A request that failed in a way worth retrying; ``error`` is the provider's exception."""

    def __init__(self, error: Exception):
        self.error = error
        self.message = f"{type(error).__name__}: {error}"
        self.attempts = 0  # set when the retries are exhausted
        super().__init__(self.message)


def with_retries(attempt: Callable[[int], T], *, max_retries: int, base_s: float, max_s: float,
                 sleep: Callable[[float], Any],
                 before_sleep: Optional[Callable[[TransientError, float], None]] = None) -> T:
    """``attempt(0)``, ``attempt(1)``, ... until one does not raise :class:`TransientError`.

    At most ``1 + max_retries`` attempts; the n-th retry waits ``base_s * 2**n`` seconds capped at
    ``max_s``, or the error's Retry-After if longer (capped too). ``before_sleep(error, delay)`` may
    raise to give up instead of waiting. When every attempt failed, the last ``TransientError`` is
    raised with ``attempts`` set. Any other exception goes straight through.
    """
    backoff = wait_exponential(multiplier=base_s, max=max_s)

    def wait(state: RetryCallState) -> float:
        hint = retry_after(state.outcome.exception().error) or 0.0
        return max(backoff(state), min(max_s, hint))

    def announce(state: RetryCallState) -> None:
        if before_sleep is not None:
            before_sleep(state.outcome.exception(), state.next_action.sleep)

    retrying = Retrying(stop=stop_after_attempt(max_retries + 1), wait=wait, sleep=lambda s: sleep(float(s)),
                        retry=retry_if_exception_type(TransientError), before_sleep=announce)
    numbers = itertools.count()
    try:
        return retrying(lambda: attempt(next(numbers)))
    except RetryError as gave_up:
        last = gave_up.last_attempt.exception()
        last.attempts = gave_up.last_attempt.attempt_number
        raise last from None
