"""``LLMClient``: one agent session's access to a model, composed of small parts.

``LLMClient(model_cfg, budget, transcript_path, cache_dir, replay)`` sends chat completions through
the backend (``backend.py``: ``litellm.completion``, priced by ``pricing.py``) and, before every
request, checks the session's limits (``limits.py``: wall clock since the client was made, API
calls with retries included, cost so far + an upper bound for the next call). Transient errors
(429 / 5xx / timeouts / connection errors) are retried (``retry.py``); when they persist, and on
authentication, permission, unknown-model, bad-request and context-window errors, the client raises
:class:`SessionStopped` with a message that says what happened and what to do
(``SessionStopped.fatal``: no later session can get past it; the agent re-raises those).

Every request is appended to ``transcript_path`` (``transcript.py``) the moment it returns or fails:
the messages added since the previous call, tool names, params, the response, usage, cost,
latency, and the provider's resolved model (``response_model``) and ``system_fingerprint`` where it
sends them. Each answer's cost is also charged to the sweep's ledger (``limits.SweepLedger``), and a
new client (a new session) is refused once the sweep has spent ``budget.sweep_cost_usd``. Successful responses are stored in ``cache_dir`` (``cache.py``) under a hash of the request
(model, messages, tools, params, seed); with ``replay=True`` they come from that cache only and a
request not in it stops the session. The API key is read from the environment variable named by
``model.api_key_env`` and every file write is scrubbed of it.
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Callable, Optional

from clo.llm.backend import LiteLLMBackend, load_litellm
from clo.llm.cache import OCCURRENCES, Occurrences, Replay, ResponseCache, request_key
from clo.llm.completion import Completion
from clo.llm.errors import SessionStopped, classify, explain
from clo.llm.limits import SessionLimits, SweepBudgetExhausted, SweepLedger, Usage
from clo.llm.options import check_credentials, provider_params
from clo.llm.pricing import Pricing
from clo.llm.retry import TransientError, with_retries
from clo.llm.transcript import Redactor, Transcript


class LLMClient:
    def __init__(self, model_cfg: Any, budget: Any, transcript_path: Optional[Path] = None,
                 cache_dir: Optional[Path] = None, replay: Optional[bool] = None, *,
                 seed: Any = 0, session: str = "", sleep: Callable[[float], Any] = time.sleep):
        self.model: str = getattr(model_cfg, "model", None)
        if not self.model:
            raise SessionStopped("backend litellm needs model.model (a litellm model string)", "credentials")
        self.options = model_cfg.client
        self.api_key_env: Optional[str] = getattr(model_cfg, "api_key_env", None)
        self.replay = bool(model_cfg.replay if replay is None else replay)
        self.seed, self._sleep = seed, sleep
        self.usage = Usage()
        self.limits = SessionLimits(budget, self.model)
        api_key = os.environ.get(self.api_key_env) if self.api_key_env else None
        if self.api_key_env and not api_key and not self.replay:
            check_credentials(model_cfg)  # raises with the full message
        self.redact = Redactor([api_key])
        self.transcript = Transcript(transcript_path, session, self.redact)
        self.pricing = Pricing(self.model, provider_params(model_cfg), self.options)
        self.backend = LiteLLMBackend(self.model, getattr(model_cfg, "api_base", None), api_key, self.pricing)
        cache_dir = cache_dir or getattr(model_cfg, "cache_dir", None)
        self.cache = ResponseCache(Path(cache_dir), self.redact) if cache_dir else None
        # the run's counter of identical requests (cache.py), beside <run_dir>/llm/calls.jsonl
        llm_dir = Path(transcript_path).parent if transcript_path else None
        self.occurrences = Occurrences(llm_dir / OCCURRENCES if llm_dir else None, llm_dir.parent.name if llm_dir else "")
        self._replay = self._open_replay()
        self._sent_messages: list = []
        self.ledger = SweepLedger.of(budget)
        if not self.replay:  # a replayed session spends nothing
            self._check_sweep_budget()

    def _check_sweep_budget(self) -> None:
        """No new session once the sweep has spent ``budget.sweep_cost_usd`` (recorded, then raised)."""
        try:
            self.ledger.check()
        except SweepBudgetExhausted as exc:
            self.log_event({"event": "session_stopped", "kind": exc.kind, "reason": exc.reason, "totals": self.totals()})
            raise

    def _open_replay(self) -> Optional[Replay]:
        if not self.replay:
            return None
        if self.cache is None:
            raise SessionStopped("model.replay=true needs a cache directory (model.cache_dir)", "replay_miss")
        if not self.cache.root.is_dir():
            raise SessionStopped(f"replay=true but the cache directory {self.cache.root} does not exist",
                                 "replay_miss")
        return Replay(self.cache, self.occurrences)

    # ------------------------------------------------------------------ session state
    @property
    def transcript_path(self) -> Optional[Path]:
        return self.transcript.path

    @property
    def elapsed_s(self) -> float:
        return self.limits.elapsed_s

    def totals(self) -> dict:
        return self.usage.totals()

    def log_event(self, record: dict) -> None:
        """Append one record to the transcript (scrubbed of secrets), flushed at once."""
        self.transcript.write(record)

    def _stop(self, reason: str, kind: str) -> SessionStopped:
        exc = SessionStopped(self.redact(reason), kind)
        self.log_event({"event": "session_stopped", "kind": kind, "reason": exc.reason,
                        "totals": self.totals(), "elapsed_s": round(self.elapsed_s, 3)})
        return exc

    # ------------------------------------------------------------------ the call
    def complete(self, messages: list[dict], tools: Optional[list[dict]] = None) -> Completion:
        """One chat completion under the session's limits (retries included)."""
        litellm = load_litellm()
        self.pricing.register(litellm)
        params = self.pricing.request_params(litellm)
        key = request_key(self.model, messages, tools, params, self.seed)
        request = {**self._new_messages(messages), "model": self.model,
                   "tools": [t["function"]["name"] for t in tools or []], "params": params, "cache_key": key}

        def attempt(number: int) -> Completion:
            estimate, n_in = self.pricing.estimate(litellm, messages, tools)
            stop = self.limits.violation(self.usage, estimate)
            if stop is not None:
                raise self._stop(*stop)
            self.usage.calls += 1
            record = {"event": "llm_call", "call": self.usage.calls, "attempt": number,
                      "estimate_usd": estimate, "prompt_tokens_estimate": n_in, **request}
            if self._replay is not None:
                return self._from_cache(key, record)
            return self._send(litellm, messages, tools, params, key, record)

        try:
            return with_retries(attempt, max_retries=int(self.options.max_retries),
                                base_s=float(self.options.retry_base_s), max_s=float(self.options.retry_max_s),
                                sleep=self._sleep, before_sleep=self._before_backoff)
        except TransientError as failed:
            raise self._stop(f"{self.model}: the provider kept failing ({failed.attempts} attempts, last: "
                             f"{failed.message}); ending this agent session", "provider_error") from None

    def _new_messages(self, messages: list[dict]) -> dict:
        """The messages added since the previous call (all of them when the history changed)."""
        offset = len(self._sent_messages)
        if messages[:offset] != self._sent_messages:
            offset = 0
        self._sent_messages = list(messages)
        return {"messages_offset": offset, "messages": messages[offset:]}

    def _before_backoff(self, error: TransientError, delay: float) -> None:
        if self.elapsed_s + delay >= self.limits.wall_clock_s:
            raise self._stop(f"wall-clock limit would be reached while backing off after {error.message}",
                             "wall_clock")

    def _send(self, litellm: Any, messages: list, tools: Optional[list], params: dict, key: str,
              record: dict) -> Completion:
        timeout = max(0.1, min(float(self.options.timeout_s), self.limits.remaining_s))
        t0 = time.monotonic()
        try:
            comp = self.backend.send(messages, tools, params, timeout)
        except Exception as exc:  # noqa: BLE001 - classified below
            kind = classify(litellm, exc)
            if kind is None:
                raise
            msg = f"{type(exc).__name__}: {exc}"
            self.log_event({**record, "latency_s": round(time.monotonic() - t0, 3),
                            "error": {"type": type(exc).__name__, "kind": kind, "message": msg,
                                      "status": getattr(exc, "status_code", None)},
                            "totals": self.totals()})
            if kind == "transient":
                raise TransientError(exc) from None
            raise self._stop(explain(kind, msg, self.model, self.api_key_env), kind) from None
        self.usage.add(comp.prompt_tokens, comp.completion_tokens, comp.cost_usd)
        self.ledger.charge(comp.cost_usd, session=self.transcript.session, calls=str(self.transcript_path), model=self.model)
        if self.cache is not None:
            self.cache.put(key, self.model, comp.cache_entry(), self.occurrences.of(key), self.occurrences.run)
        self.occurrences.advance(key)
        self._log_answer(record, comp)
        return comp

    def _from_cache(self, key: str, record: dict) -> Completion:
        hit = self._replay.next(key)
        if hit is None:
            self.usage.calls -= 1  # nothing was served
            raise self._stop(f"replay: request {key[:12]} (call {record['call']} of this session; asked "
                             f"{self.occurrences.of(key)} time(s) before in this run) is not in the cache "
                             f"{self.cache.root} that often; the session differs from the recorded one "
                             "(prompts, model, params or seed changed)", "replay_miss")
        comp = Completion.from_cache(hit)
        self.usage.add(comp.prompt_tokens, comp.completion_tokens, comp.cost_usd)
        self._log_answer(record, comp)
        return comp

    def _log_answer(self, record: dict, comp: Completion) -> None:
        known = {} if comp.cached else {"cost_known": comp.cost_known}
        served = {("response_model" if k == "model" else k): v for k, v in comp.provenance.items()}
        self.log_event({**record, **served, "response": comp.message, "finish_reason": comp.finish_reason,
                        "usage": {"prompt_tokens": comp.prompt_tokens, "completion_tokens": comp.completion_tokens},
                        "cost_usd": comp.cost_usd, **known, "latency_s": round(comp.latency_s, 3),
                        "cached": comp.cached, "totals": self.totals()})
