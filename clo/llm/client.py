"""A thin litellm client for one agent session.

``LLMClient(model_cfg, budget, transcript_path, cache_dir, replay)`` sends chat completions through
``litellm.completion`` and enforces the per-session budget (``BudgetConfig``: ``wall_clock_s``,
``api_calls``, ``cost_usd``) *before* every request:

* wall clock since the client was made (one client = one agent session);
* API calls: every request sent to the provider counts, retries included (so the number of
  requests that reach the provider never exceeds ``api_calls``);
* cost: spent so far + an upper bound for the next call (prompt tokens counted with litellm's
  token counter, +5 %, plus ``max_tokens`` completion tokens, priced from litellm's cost map or
  from prices given in the config) must stay within ``cost_usd``.

Errors: 429 / 5xx / timeouts / connection errors are retried with exponential backoff
(``max_retries`` retries, ``retry_base_s`` * 2**n, capped at ``retry_max_s``, Retry-After honoured);
when they persist, and on authentication, permission, unknown-model, bad-request and
context-window errors, the client raises :class:`SessionStopped` with a message that says what
happened and what to do. ``SessionStopped.fatal`` marks the ones no later session can get past
(bad key, unknown model, bad request, replay miss): the agent re-raises those, and ends the
session quietly for the others (limits reached, provider unavailable, context window).

Every request is appended to ``transcript_path`` (jsonl) the moment it returns or fails: the
messages added since the previous call, tool names, params, the response (content, tool calls),
usage, cost, latency. Every successful response is stored in ``cache_dir`` under a hash of the
request (model, messages, tools, params, seed); with ``replay=True`` responses come from that
cache only, no request is sent, and a request that is not in the cache stops the session with a
clear error. The API key is read from the environment variable named by ``model.api_key_env``
and is never written anywhere (every file write is scrubbed of it).

Options that are not litellm parameters are read from the ``ModelConfig`` attribute of that name
if it exists, else from ``model.params`` (and are not sent to litellm), see ``CLIENT_KEYS``.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Optional

log = logging.getLogger(__name__)

#: client-side options: ``ModelConfig`` attribute if present, else ``model.params[key]``
CLIENT_KEYS = {
    "input_cost_per_token": None,   # USD per prompt token (registered with litellm.register_model)
    "output_cost_per_token": None,  # USD per completion token
    "max_input_tokens": None,       # context window of a model litellm does not know
    "timeout_s": 300.0,             # per request (also capped by the remaining wall clock)
    "max_retries": 4,               # retries after a 429 / 5xx / timeout / connection error
    "retry_base_s": 2.0,            # first backoff; doubles each retry
    "retry_max_s": 60.0,            # backoff cap
    "cache_dir": None,              # response cache (default: chosen by the agent, run_dir/llm/cache)
    "replay": False,                # serve responses from cache_dir only; no network
    "tool_calling": True,           # agent: offer tools (False: text protocol only)
    "max_turns": 40,                # agent: model turns per session (api_calls caps it too)
    "python_timeout_s": 60.0,       # agent: run_python wall-clock limit
    "max_tool_output_chars": 12000,  # agent: longest tool result shown to the model
}
DEFAULT_MAX_TOKENS = 8192  # completion bound when neither params nor litellm's map give one
_FATAL = {"auth", "credentials", "not_found", "bad_request", "replay_miss"}


class SessionStopped(RuntimeError):
    """The agent session must end now; ``kind`` says why, ``reason`` says it for humans."""

    def __init__(self, reason: str, kind: str = "stopped"):
        super().__init__(reason)
        self.reason = reason
        self.kind = kind

    @property
    def fatal(self) -> bool:
        """True when later sessions would fail the same way (the run should stop)."""
        return self.kind in _FATAL


@dataclass
class Completion:
    """One assistant answer, as a plain OpenAI-style message dict plus its usage."""

    message: dict
    finish_reason: Optional[str]
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0
    latency_s: float = 0.0
    cached: bool = False

    @property
    def content(self) -> str:
        return self.message.get("content") or ""

    @property
    def tool_calls(self) -> list[dict]:
        return self.message.get("tool_calls") or []


# ---------------------------------------------------------------------------- config helpers

def _plain(obj: Any) -> Any:
    """OmegaConf containers -> plain Python (without importing omegaconf when not needed)."""
    if type(obj).__module__.startswith("omegaconf"):
        from omegaconf import OmegaConf
        return OmegaConf.to_container(obj, resolve=True)
    return obj


def _field(cfg: Any, name: str, default: Any = None) -> Any:
    try:
        value = getattr(cfg, name)
    except Exception:  # struct DictConfig: unknown key
        return default
    return default if value is None else value


def model_params(model_cfg: Any) -> dict:
    return dict(_plain(_field(model_cfg, "params", {})) or {})


def client_option(model_cfg: Any, name: str, default: Any = None) -> Any:
    """A client/agent option: ``ModelConfig.<name>`` if that field exists, else ``params[name]``."""
    if default is None:
        default = CLIENT_KEYS.get(name)
    value = _field(model_cfg, name, None)
    if value is None:
        value = model_params(model_cfg).get(name)
    return default if value is None else _plain(value)


def litellm_params(model_cfg: Any) -> dict:
    """``model.params`` minus the client-side options: what is passed to litellm.completion."""
    return {k: v for k, v in model_params(model_cfg).items() if k not in CLIENT_KEYS}


def _truthy(v: Any) -> bool:
    return v if isinstance(v, bool) else str(v).strip().lower() in ("1", "true", "yes", "on")


def check_credentials(model_cfg: Any) -> None:
    """Fail early (before any simulation) when the configured API key is missing.

    Does nothing for non-litellm backends, for models without ``api_key_env`` (local servers) and
    in replay mode. Never imports litellm.
    """
    if _field(model_cfg, "backend", "") != "litellm":
        return
    if not _field(model_cfg, "model", None):
        raise SessionStopped(f"model={_field(model_cfg, 'name', '?')}: backend litellm needs `model` "
                             "(a litellm model string such as openai/gpt-4o)", "credentials")
    if _truthy(client_option(model_cfg, "replay")):
        return
    env = _field(model_cfg, "api_key_env", None)
    if env and not os.environ.get(env):
        raise SessionStopped(
            f"model={_field(model_cfg, 'name', '?')} ({model_cfg.model}) reads its API key from the "
            f"environment variable {env}, which is not set: `export {env}=...` and run again "
            f"(or model.api_key_env=null for a server without keys, or "
            f"model.replay=true to replay a cached session)", "credentials")


# ---------------------------------------------------------------------------- litellm (lazy)

_LITELLM = None


def _litellm():
    global _LITELLM
    if _LITELLM is None:
        os.environ["LITELLM_LOCAL_MODEL_COST_MAP"] = "True"  # never fetch the cost map
        import warnings
        warnings.filterwarnings("ignore", message=".*ReadOnly.*", category=UserWarning)  # pydantic, on import
        import litellm
        litellm.suppress_debug_info = True
        litellm.telemetry = False
        for name in ("LiteLLM", "LiteLLM Router", "LiteLLM Proxy"):
            logging.getLogger(name).setLevel(logging.WARNING)  # one INFO line per call otherwise
        _LITELLM = litellm
    return _LITELLM


def _transient_types(litellm) -> tuple:
    names = ("RateLimitError", "ServiceUnavailableError", "InternalServerError", "Timeout",
             "APIConnectionError", "BadGatewayError")
    return tuple(getattr(litellm, n) for n in names if hasattr(litellm, n))


def _classify(litellm, exc: Exception) -> Optional[str]:
    """'transient' | a SessionStopped kind | None (not an API error: re-raise)."""
    if isinstance(exc, litellm.ContextWindowExceededError):
        return "context_window"
    if isinstance(exc, litellm.AuthenticationError):
        return "auth"
    if isinstance(exc, litellm.PermissionDeniedError):
        return "auth"
    if isinstance(exc, litellm.NotFoundError):
        return "not_found"
    if isinstance(exc, _transient_types(litellm)):
        return "transient"
    if isinstance(exc, (litellm.BadRequestError, litellm.UnprocessableEntityError,
                        litellm.UnsupportedParamsError)):
        return "bad_request"
    status = getattr(exc, "status_code", None)
    if isinstance(exc, litellm.APIError) or status is not None:
        try:
            status = int(status)
        except (TypeError, ValueError):
            return "bad_request"
        return "transient" if status == 429 or status >= 500 else "bad_request"
    return None


def _retry_after(exc: Exception) -> Optional[float]:
    resp = getattr(exc, "response", None)
    headers = getattr(resp, "headers", None) or {}
    try:
        value = headers.get("retry-after")
        return float(value) if value is not None else None
    except (TypeError, ValueError, AttributeError):
        return None


def _message_dict(msg: Any) -> dict:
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


# ---------------------------------------------------------------------------- cache

class ResponseCache:
    """``dir/ab/<sha256>.json`` = {"key", "model", "responses": [...]} (one entry per occurrence)."""

    def __init__(self, root: Path, redact):
        self.root = Path(root)
        self.redact = redact

    def _path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.json"

    def get(self, key: str, occurrence: int) -> Optional[dict]:
        p = self._path(key)
        if not p.exists():
            return None
        responses = json.loads(p.read_text())["responses"]
        return responses[min(occurrence, len(responses) - 1)] if responses else None

    def put(self, key: str, model: str, response: dict) -> None:
        p = self._path(key)
        p.parent.mkdir(parents=True, exist_ok=True)
        data = json.loads(p.read_text()) if p.exists() else {"key": key, "model": model, "responses": []}
        data["responses"].append(response)
        tmp = p.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(self.redact(json.dumps(data, indent=1, default=str)))
        os.replace(tmp, p)


def request_key(model: str, messages: list, tools: Optional[list], params: dict, seed: Any) -> str:
    blob = json.dumps({"model": model, "messages": messages, "tools": tools, "params": params,
                       "seed": seed}, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


# ---------------------------------------------------------------------------- client

@dataclass
class _Usage:
    calls: int = 0               # requests sent (or served from the replay cache)
    completions: int = 0         # requests that returned an answer
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0


class LLMClient:
    def __init__(self, model_cfg: Any, budget: Any, transcript_path: Optional[Path] = None,
                 cache_dir: Optional[Path] = None, replay: Optional[bool] = None, *,
                 seed: Any = 0, session: str = "", sleep=time.sleep):
        self.cfg = model_cfg
        self.model: str = _field(model_cfg, "model", None)
        if not self.model:
            raise SessionStopped("backend litellm needs model.model (a litellm model string)", "credentials")
        self.name = _field(model_cfg, "name", self.model)
        self.api_base = _field(model_cfg, "api_base", None)
        self.params = litellm_params(model_cfg)
        self.wall_clock_s = float(_field(budget, "wall_clock_s", 1800.0))
        self.max_calls = int(_field(budget, "api_calls", 80))
        self.cost_cap = float(_field(budget, "cost_usd", float("inf")))
        self.timeout_s = float(client_option(model_cfg, "timeout_s"))
        self.max_retries = int(client_option(model_cfg, "max_retries"))
        self.retry_base_s = float(client_option(model_cfg, "retry_base_s"))
        self.retry_max_s = float(client_option(model_cfg, "retry_max_s"))
        self.replay = _truthy(client_option(model_cfg, "replay") if replay is None else replay)
        cache_dir = cache_dir or client_option(model_cfg, "cache_dir")
        self.transcript_path = Path(transcript_path) if transcript_path else None
        self.seed, self.session, self._sleep = seed, session, sleep
        self.usage = _Usage()
        self.started = time.monotonic()
        self._sent_messages: list = []
        self._occurrences: dict[str, int] = {}
        self._warned_cost = False

        env = _field(model_cfg, "api_key_env", None)
        self._api_key = os.environ.get(env) if env else None
        if env and not self._api_key and not self.replay:
            check_credentials(model_cfg)  # raises with the full message
        self._secrets = [s for s in (self._api_key,) if s and len(s) >= 4]
        self.cache = ResponseCache(Path(cache_dir), self.redact) if cache_dir else None
        if self.replay and self.cache is None:
            raise SessionStopped("model.replay=true needs a cache directory (model.cache_dir)", "replay_miss")
        if self.replay and not self.cache.root.is_dir():
            raise SessionStopped(f"replay=true but the cache directory {self.cache.root} does not exist",
                                 "replay_miss")
        self.in_price = client_option(model_cfg, "input_cost_per_token")
        self.out_price = client_option(model_cfg, "output_cost_per_token")
        self._registered = False

    # ------------------------------------------------------------------ helpers
    def redact(self, text: str) -> str:
        for s in self._secrets:
            text = text.replace(s, "[REDACTED]")
        return text

    @property
    def elapsed_s(self) -> float:
        return time.monotonic() - self.started

    def totals(self) -> dict:
        u = self.usage
        return {"calls": u.calls, "completions": u.completions, "prompt_tokens": u.prompt_tokens,
                "completion_tokens": u.completion_tokens, "cost_usd": round(u.cost_usd, 8)}

    def log_event(self, record: dict) -> None:
        """Append one record to the transcript (scrubbed of secrets), flushed at once."""
        if self.transcript_path is None:
            return
        record = {"time": datetime.now(timezone.utc).isoformat(timespec="milliseconds"),
                  "session": self.session, **record}
        self.transcript_path.parent.mkdir(parents=True, exist_ok=True)
        with self.transcript_path.open("a") as f:
            f.write(self.redact(json.dumps(record, default=str)) + "\n")

    def _stop(self, reason: str, kind: str) -> SessionStopped:
        exc = SessionStopped(self.redact(reason), kind)
        self.log_event({"event": "session_stopped", "kind": kind, "reason": exc.reason,
                        "totals": self.totals(), "elapsed_s": round(self.elapsed_s, 3)})
        return exc

    def _register(self, litellm) -> None:
        if self._registered:
            return
        self._registered = True
        if self.in_price is None and self.out_price is None:
            return
        self.in_price = float(self.in_price or 0.0)
        self.out_price = float(self.out_price or 0.0)
        provider = self.model.split("/", 1)[0] if "/" in self.model else "openai"
        entry = {"input_cost_per_token": self.in_price, "output_cost_per_token": self.out_price,
                 "litellm_provider": provider, "mode": "chat"}
        if client_option(self.cfg, "max_input_tokens"):
            entry["max_input_tokens"] = int(client_option(self.cfg, "max_input_tokens"))
        lg = logging.getLogger("LiteLLM")
        level = lg.level
        lg.setLevel(logging.ERROR)  # register_model warns about cache-token prices we do not use
        try:
            litellm.register_model({self.model: entry})
        finally:
            lg.setLevel(level)

    def _model_info(self, litellm) -> dict:
        try:
            return litellm.get_model_info(self.model) or {}
        except Exception:
            return {}

    def _prices(self, litellm) -> Optional[tuple[float, float]]:
        if self.in_price is not None or self.out_price is not None:
            return float(self.in_price or 0.0), float(self.out_price or 0.0)
        info = self._model_info(litellm)
        if info.get("input_cost_per_token") is None and info.get("output_cost_per_token") is None:
            return None
        return float(info.get("input_cost_per_token") or 0.0), float(info.get("output_cost_per_token") or 0.0)

    def _max_tokens(self, litellm) -> int:
        for k in ("max_tokens", "max_completion_tokens"):
            if self.params.get(k):
                return int(self.params[k])
        info = self._model_info(litellm)
        return int(info.get("max_output_tokens") or info.get("max_tokens") or DEFAULT_MAX_TOKENS)

    def _estimate(self, litellm, messages: list, tools: Optional[list]) -> tuple[Optional[float], int]:
        try:
            n_in = litellm.token_counter(model=self.model, messages=messages, tools=tools)
        except Exception:
            n_in = len(json.dumps(messages, default=str)) // 3  # crude, on the safe side
        prices = self._prices(litellm)
        if prices is None:
            return None, n_in
        return (n_in * 1.05 + 32) * prices[0] + self._max_tokens(litellm) * prices[1], n_in

    def _cost(self, litellm, raw: Any, prompt_tokens: int, completion_tokens: int) -> tuple[float, bool]:
        if self.in_price is not None or self.out_price is not None:
            return prompt_tokens * float(self.in_price or 0) + completion_tokens * float(self.out_price or 0), True
        try:
            return float(litellm.completion_cost(completion_response=raw, model=self.model)), True
        except Exception:
            prices = self._prices(litellm)
            if prices is None:
                return 0.0, False
            return prompt_tokens * prices[0] + completion_tokens * prices[1], True

    def _check_limits(self, estimate: Optional[float]) -> None:
        if self.elapsed_s >= self.wall_clock_s:
            raise self._stop(f"wall-clock limit reached: {self.elapsed_s:.0f} s of {self.wall_clock_s:.0f} s "
                             "for this agent session (budget.wall_clock_s)", "wall_clock")
        if self.usage.calls >= self.max_calls:
            raise self._stop(f"API-call limit reached: {self.usage.calls} of {self.max_calls} calls for "
                             "this agent session (budget.api_calls)", "api_calls")
        if estimate is not None and self.usage.cost_usd + estimate > self.cost_cap:
            raise self._stop(f"cost cap: ${self.usage.cost_usd:.4f} spent, the next call may cost up to "
                             f"${estimate:.4f}, cap ${self.cost_cap:.4f} for this agent session "
                             "(budget.cost_usd)", "cost_cap")
        if estimate is None and self.cost_cap != float("inf") and not self._warned_cost:
            self._warned_cost = True
            log.warning("no price known for %s: the cost cap cannot be enforced (set "
                        "model.params.input_cost_per_token / output_cost_per_token)", self.model)

    # ------------------------------------------------------------------ the call
    def complete(self, messages: list[dict], tools: Optional[list[dict]] = None) -> Completion:
        """One chat completion under the session's limits (retries included)."""
        litellm = _litellm()
        self._register(litellm)
        params = dict(self.params)
        if self._prices(litellm) is not None and not (params.get("max_tokens") or params.get("max_completion_tokens")):
            params["max_tokens"] = self._max_tokens(litellm)  # so that the cost bound holds
        key = request_key(self.model, messages, tools, params, self.seed)
        offset = len(self._sent_messages)
        if messages[:offset] != self._sent_messages:
            offset = 0
        delta = {"messages_offset": offset, "messages": messages[offset:], "model": self.model,
                 "tools": [t["function"]["name"] for t in tools or []], "params": params, "cache_key": key}
        self._sent_messages = list(messages)

        attempt = 0
        while True:
            estimate, n_in = self._estimate(litellm, messages, tools)
            self._check_limits(estimate)
            self.usage.calls += 1
            t0 = time.monotonic()
            record = {"event": "llm_call", "call": self.usage.calls, "attempt": attempt,
                      "estimate_usd": estimate, "prompt_tokens_estimate": n_in, **delta}
            if self.replay:
                return self._from_cache(key, record)
            timeout = max(0.1, min(self.timeout_s, self.wall_clock_s - self.elapsed_s))
            try:
                raw = litellm.completion(
                    model=self.model, messages=messages, tools=tools or None, api_base=self.api_base,
                    api_key=self._api_key or self._default_key(), timeout=timeout, max_retries=0,
                    num_retries=0, drop_params=True, _skip_mcp_handler=True, **params)
            except Exception as exc:  # noqa: BLE001 - classified below
                kind = _classify(litellm, exc)
                if kind is None:
                    raise
                latency = time.monotonic() - t0
                msg = f"{type(exc).__name__}: {exc}"
                self.log_event({**record, "latency_s": round(latency, 3),
                                "error": {"type": type(exc).__name__, "kind": kind, "message": msg,
                                          "status": getattr(exc, "status_code", None)},
                                "totals": self.totals()})
                if kind != "transient":
                    raise self._stop(self._explain(kind, msg), kind) from None
                if attempt >= self.max_retries:
                    raise self._stop(f"{self.model}: the provider kept failing ({attempt + 1} attempts, last: "
                                     f"{msg}); ending this agent session", "provider_error") from None
                delay = min(self.retry_max_s, self.retry_base_s * 2 ** attempt)
                delay = max(delay, min(self.retry_max_s, _retry_after(exc) or 0.0))
                if self.elapsed_s + delay >= self.wall_clock_s:
                    raise self._stop(f"wall-clock limit would be reached while backing off after {msg}",
                                     "wall_clock") from None
                self._sleep(delay)
                attempt += 1
                continue
            latency = time.monotonic() - t0
            return self._accept(litellm, raw, key, record, latency)

    def _default_key(self) -> Optional[str]:
        # OpenAI-compatible servers without keys (vLLM, llama.cpp): the SDK insists on some key
        if not _field(self.cfg, "api_key_env", None) and self.api_base:
            return "EMPTY"
        return None

    def _explain(self, kind: str, msg: str) -> str:
        env = _field(self.cfg, "api_key_env", None)
        if kind == "auth":
            return (f"{self.model}: authentication failed ({msg}). Check the key in ${env}" if env else
                    f"{self.model}: authentication failed ({msg}). Set model.api_key_env")
        if kind == "context_window":
            return (f"{self.model}: the prompt no longer fits the model's context window ({msg}); "
                    "ending this agent session")
        if kind == "not_found":
            return f"{self.model}: model or endpoint not found ({msg}). Check model.model and model.api_base"
        return f"{self.model}: the request was rejected ({msg}). Check model.params"

    def _accept(self, litellm, raw: Any, key: str, record: dict, latency: float) -> Completion:
        choice = raw.choices[0]
        message = _message_dict(choice.message)
        usage = getattr(raw, "usage", None)
        pt = int(getattr(usage, "prompt_tokens", 0) or 0)
        ct = int(getattr(usage, "completion_tokens", 0) or 0)
        cost, known = self._cost(litellm, raw, pt, ct)
        comp = Completion(message, getattr(choice, "finish_reason", None), pt, ct, cost, latency, False)
        self._account(comp)
        if self.cache is not None:
            self.cache.put(key, self.model, {"message": message, "finish_reason": comp.finish_reason,
                                             "prompt_tokens": pt, "completion_tokens": ct, "cost_usd": cost})
        self.log_event({**record, "response": message, "finish_reason": comp.finish_reason,
                        "usage": {"prompt_tokens": pt, "completion_tokens": ct}, "cost_usd": cost,
                        "cost_known": known, "latency_s": round(latency, 3), "cached": False,
                        "totals": self.totals()})
        return comp

    def _from_cache(self, key: str, record: dict) -> Completion:
        n = self._occurrences.get(key, 0)
        hit = self.cache.get(key, n)
        if hit is None:
            self.usage.calls -= 1  # nothing was served
            raise self._stop(f"replay: request {key[:12]} (call {record['call']} of this session) is not in "
                             f"the cache {self.cache.root}; the session differs from the recorded one "
                             "(prompts, model, params or seed changed)", "replay_miss")
        self._occurrences[key] = n + 1
        comp = Completion(hit["message"], hit.get("finish_reason"), int(hit.get("prompt_tokens", 0)),
                          int(hit.get("completion_tokens", 0)), float(hit.get("cost_usd", 0.0)), 0.0, True)
        self._account(comp)
        self.log_event({**record, "response": comp.message, "finish_reason": comp.finish_reason,
                        "usage": {"prompt_tokens": comp.prompt_tokens, "completion_tokens": comp.completion_tokens},
                        "cost_usd": comp.cost_usd, "latency_s": 0.0, "cached": True, "totals": self.totals()})
        return comp

    def _account(self, comp: Completion) -> None:
        self.usage.completions += 1
        self.usage.prompt_tokens += comp.prompt_tokens
        self.usage.completion_tokens += comp.completion_tokens
        self.usage.cost_usd += comp.cost_usd
