"""mini-swe-agent's ``Model`` protocol over clo's ``LLMClient``.

Every request goes through the session's client, so its limits (checked before each call: API
calls, wall clock, cost so far plus an upper bound for the next call), retries, response cache,
``model.replay`` and ``llm/calls.jsonl`` hold exactly as for the tool loop, and so does the
context window (the agent's history is condensed in place before a request that would overflow
it, ``clo/agents/tools/window.py``). Actions are parsed and observations formatted by
mini-swe-agent's own helpers (tool calls, or its text protocol).
"""
from __future__ import annotations

import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Callable

from minisweagent.exceptions import FormatError
from minisweagent.models.utils.actions_text import format_observation_messages, parse_regex_actions
from minisweagent.models.utils.actions_toolcall import (BASH_TOOL, format_toolcall_observation_messages,
                                                         parse_toolcall_actions)
from minisweagent.models.utils.openai_multimodal import DEFAULT_MULTIMODAL_REGEX, expand_multimodal_content

from clo.agents.tools.window import Window, sent
from clo.llm import LLMClient

#: mini-swe-agent's text protocol: one fenced ```mswea_bash_command block per answer
ACTION_REGEX = r"```mswea_bash_command\s*\n(.*?)\n```"


class ClientModel:
    """``query`` / ``format_message`` / ``format_observation_messages`` for DefaultAgent."""

    def __init__(self, client: LLMClient, *, tool_calling: bool, observation_template: str,
                 format_error_template: str, multimodal: bool, policy_file: Path, log: Callable[[dict], None]):
        self.client, self.tool_calling, self.log = client, tool_calling, log
        self.window = Window(client, policy_file, [BASH_TOOL] if tool_calling else None)
        self.config = SimpleNamespace(model_name=client.model, observation_template=observation_template,
                                      format_error_template=format_error_template,
                                      multimodal_regex=DEFAULT_MULTIMODAL_REGEX if multimodal else "")

    def query(self, messages: list[dict], **kwargs: Any) -> dict:
        """The next answer to the agent's ``messages`` (condensed in place when they would not fit)."""
        comp = self.window.send(messages, lambda history: self.client.complete(sent(history), tools=self.window.tools),
                                self.log)
        extra = {"cost": comp.cost_usd, "response": comp.cache_entry(), "timestamp": time.time()}
        try:
            actions = self._parse_actions(comp)
        except FormatError as exc:
            exc.messages[0]["extra"].update(extra)
            raise
        message = sent([comp.message])[0]
        message.setdefault("content", None)
        message["extra"] = {"actions": actions, **extra}
        return message

    def _parse_actions(self, comp) -> list[dict]:
        hints = {"finish_reason": comp.finish_reason}
        template = self.config.format_error_template
        if self.tool_calling:
            calls = [SimpleNamespace(id=tc.get("id"), function=SimpleNamespace(**tc["function"]))
                     for tc in comp.tool_calls]
            return parse_toolcall_actions(calls, format_error_template=template, template_kwargs=hints)
        return parse_regex_actions(comp.content, action_regex=ACTION_REGEX, format_error_template=template,
                                   template_kwargs=hints)

    def format_message(self, **kwargs: Any) -> dict:
        return expand_multimodal_content(kwargs, pattern=self.config.multimodal_regex)

    def format_observation_messages(self, message: dict, outputs: list[dict],
                                    template_vars: dict | None = None) -> list[dict]:
        common = dict(observation_template=self.config.observation_template, template_vars=template_vars,
                      multimodal_regex=self.config.multimodal_regex)
        if self.tool_calling:
            return format_toolcall_observation_messages(actions=message.get("extra", {}).get("actions", []),
                                                        outputs=outputs, **common)
        return format_observation_messages(outputs, **common)

    def get_template_vars(self, **kwargs: Any) -> dict:
        return {"model_name": self.client.model}

    def serialize(self) -> dict:
        return {"info": {"config": {"model": {"model_name": self.client.model, "tool_calling": self.tool_calling,
                                              "via": "clo.llm.LLMClient"},
                                    "model_type": f"{__name__}.{type(self).__name__}"}}}
