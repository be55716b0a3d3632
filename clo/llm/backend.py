"""The provider call: ``litellm.completion`` (imported lazily, never fetching the cost map) with the
session's key, one attempt per call (retries are the client's), and the answer with its cost."""
from __future__ import annotations

import logging
import os
import time
from typing import Any, Optional

from clo.llm.completion import Completion, message_dict, provenance, token_usage
from clo.llm.pricing import Pricing

_LITELLM = None


def load_litellm() -> Any:
    """litellm, imported at the first call (so the CLI and ``model=synth`` runs never load it)."""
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


class LiteLLMBackend:
    """Sends one chat completion to ``model`` at ``api_base`` and prices the answer."""

    def __init__(self, model: str, api_base: Optional[str], api_key: Optional[str], pricing: Pricing):
        self.model, self.api_base, self.pricing = model, api_base, pricing
        # OpenAI-compatible servers without keys (vLLM, llama.cpp): the SDK insists on some key
        self._api_key = api_key or ("EMPTY" if api_base else None)

    def send(self, messages: list, tools: Optional[list], params: dict, timeout: float) -> Completion:
        """One request; provider errors are raised as litellm raises them."""
        litellm = load_litellm()
        t0 = time.monotonic()
        raw = litellm.completion(
            model=self.model, messages=messages, tools=tools or None, api_base=self.api_base,
            api_key=self._api_key, timeout=timeout, max_retries=0, num_retries=0, drop_params=True,
            _skip_mcp_handler=True, **params)
        latency = time.monotonic() - t0
        choice = raw.choices[0]
        prompt_tokens, completion_tokens = token_usage(raw)
        cost, known = self.pricing.cost(litellm, raw, prompt_tokens, completion_tokens)
        return Completion(message_dict(choice.message), getattr(choice, "finish_reason", None), prompt_tokens,
                          completion_tokens, cost, latency, cached=False, cost_known=known, provenance=provenance(raw))
