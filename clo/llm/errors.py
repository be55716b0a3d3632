"""Why an LLM session ends: :class:`SessionStopped`, and litellm's exceptions sorted into its kinds.

Kinds: ``transient`` (429, 5xx, timeouts, connection errors: retried), ``auth``, ``not_found``,
``bad_request``, ``context_window``; the client adds ``wall_clock``, ``api_calls``, ``cost_cap``,
``provider_error`` (transient errors that persisted), ``credentials`` and ``replay_miss``; the
agents add ``loop`` (the same action failed the same way again after the model was told,
``clo/agents/tools/loops.py``). A ``context_window`` rejection is condensed and sent again by the
agents (``clo/agents/tools/window.py``); it ends a session only when nothing is left to condense.
"""
from __future__ import annotations

from typing import Any, Optional

#: kinds no later session can get past: the agent re-raises them and the run fails
FATAL_KINDS = frozenset({"auth", "credentials", "not_found", "bad_request", "replay_miss"})
#: kinds the user fixes (a key, a model name, a replay cache): ``clo`` prints them without a traceback
USER_KINDS = frozenset({"auth", "credentials", "not_found", "replay_miss"})

_TRANSIENT_NAMES = ("RateLimitError", "ServiceUnavailableError", "InternalServerError", "Timeout",
                    "APIConnectionError", "BadGatewayError")


class SessionStopped(RuntimeError):
    """The agent session must end now; ``kind`` says why, ``reason`` says it for humans."""

    def __init__(self, reason: str, kind: str = "stopped"):
        super().__init__(reason)
        self.reason = reason
        self.kind = kind

    @property
    def fatal(self) -> bool:
        """True when later sessions would fail the same way (the run should stop)."""
        return self.kind in FATAL_KINDS

    @property
    def by_user(self) -> bool:
        """True when the user must fix it (see :func:`clo.errors.is_user_error`)."""
        return self.kind in USER_KINDS


def classify(litellm: Any, exc: Exception) -> Optional[str]:
    """'transient' | a SessionStopped kind | None (not an API error: re-raise it)."""
    if isinstance(exc, litellm.ContextWindowExceededError):
        return "context_window"
    if isinstance(exc, (litellm.AuthenticationError, litellm.PermissionDeniedError)):
        return "auth"
    if isinstance(exc, litellm.NotFoundError):
        return "not_found"
    if isinstance(exc, tuple(getattr(litellm, n) for n in _TRANSIENT_NAMES if hasattr(litellm, n))):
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


def retry_after(exc: Exception) -> Optional[float]:
    """The provider's Retry-After header in seconds, if the error carries one.

    litellm keeps the provider's headers in ``litellm_response_headers``; ``response`` is its own.
    """
    for headers in (getattr(exc, "litellm_response_headers", None),
                    getattr(getattr(exc, "response", None), "headers", None)):
        try:
            value = (headers or {}).get("retry-after")
            if value is not None:
                return float(value)
        except (TypeError, ValueError, AttributeError):
            continue
    return None


def explain(kind: str, message: str, model: str, api_key_env: Optional[str]) -> str:
    """What a non-transient error means and what to do about it."""
    if kind == "auth":
        return (f"{model}: authentication failed ({message}). Check the key in ${api_key_env}" if api_key_env
                else f"{model}: authentication failed ({message}). Set model.api_key_env")
    if kind == "context_window":
        return (f"{model}: the prompt does not fit the model's context window ({message}); with "
                "model.client.context_window set to the window, sessions are condensed before each request")
    if kind == "not_found":
        return f"{model}: model or endpoint not found ({message}). Check model.model and model.api_base"
    return f"{model}: the request was rejected ({message}). Check model.params"
