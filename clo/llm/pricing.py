"""Prices of a model: the cost of an answer and an upper bound for the next request.

Prices come from ``model.client.input_cost_per_token`` / ``output_cost_per_token`` when given
(then also registered with litellm, with ``context_window`` as ``max_input_tokens``), else from litellm's cost map.
"""
from __future__ import annotations

import json
import logging
from typing import Any, Optional

DEFAULT_MAX_TOKENS = 8192  # completion bound when neither params nor litellm's map give one


class Pricing:
    def __init__(self, model: str, params: dict, client: Any):
        self.model = model
        self.params = params
        self.in_price: Optional[float] = client.input_cost_per_token
        self.out_price: Optional[float] = client.output_cost_per_token
        self.context_window: Optional[int] = client.context_window
        self._registered = False

    @property
    def configured(self) -> bool:
        return self.in_price is not None or self.out_price is not None

    def register(self, litellm: Any) -> None:
        """Tell litellm the configured prices (once; nothing when none are configured)."""
        if self._registered:
            return
        self._registered = True
        if not self.configured:
            return
        self.in_price = float(self.in_price or 0.0)
        self.out_price = float(self.out_price or 0.0)
        provider = self.model.split("/", 1)[0] if "/" in self.model else "openai"
        entry = {"input_cost_per_token": self.in_price, "output_cost_per_token": self.out_price,
                 "litellm_provider": provider, "mode": "chat"}
        if self.context_window:
            entry["max_input_tokens"] = int(self.context_window)
        lg = logging.getLogger("LiteLLM")
        level = lg.level
        lg.setLevel(logging.ERROR)  # register_model warns about cache-token prices we do not use
        try:
            litellm.register_model({self.model: entry})
        finally:
            lg.setLevel(level)

    def _model_info(self, litellm: Any) -> dict:
        try:
            return litellm.get_model_info(self.model) or {}
        except Exception:
            return {}

    def prices(self, litellm: Any) -> Optional[tuple[float, float]]:
        """(USD per prompt token, USD per completion token), or None when unknown."""
        if self.configured:
            return float(self.in_price or 0.0), float(self.out_price or 0.0)
        info = self._model_info(litellm)
        if info.get("input_cost_per_token") is None and info.get("output_cost_per_token") is None:
            return None
        return float(info.get("input_cost_per_token") or 0.0), float(info.get("output_cost_per_token") or 0.0)

    def max_tokens(self, litellm: Any) -> int:
        """The completion bound: from params, else litellm's map, else DEFAULT_MAX_TOKENS."""
        for k in ("max_tokens", "max_completion_tokens"):
            if self.params.get(k):
                return int(self.params[k])
        info = self._model_info(litellm)
        return int(info.get("max_output_tokens") or info.get("max_tokens") or DEFAULT_MAX_TOKENS)

    def request_params(self, litellm: Any) -> dict:
        """The params to send: with a ``max_tokens`` bound where a price is known (so the estimate holds)."""
        params = dict(self.params)
        if self.prices(litellm) is not None and not (params.get("max_tokens") or params.get("max_completion_tokens")):
            params["max_tokens"] = self.max_tokens(litellm)
        return params

    def estimate(self, litellm: Any, messages: list, tools: Optional[list]) -> tuple[Optional[float], int]:
        """(upper bound in USD or None when no price is known, prompt tokens counted)."""
        try:
            n_in = litellm.token_counter(model=self.model, messages=messages, tools=tools)
        except Exception:
            n_in = len(json.dumps(messages, default=str)) // 3  # crude, on the safe side
        prices = self.prices(litellm)
        if prices is None:
            return None, n_in
        return (n_in * 1.05 + 32) * prices[0] + self.max_tokens(litellm) * prices[1], n_in

    def cost(self, litellm: Any, raw: Any, prompt_tokens: int, completion_tokens: int) -> tuple[float, bool]:
        """(USD, whether a price was known) of one answer."""
        if self.configured:
            return prompt_tokens * float(self.in_price or 0) + completion_tokens * float(self.out_price or 0), True
        try:
            return float(litellm.completion_cost(completion_response=raw, model=self.model)), True
        except Exception:
            prices = self.prices(litellm)
            if prices is None:
                return 0.0, False
            return prompt_tokens * prices[0] + completion_tokens * prices[1], True
