"""The model as a controller of the episode loop (the online baseline).

At step 0, and each time the action sequence of the previous answer has run, the model gets the
current observation (:mod:`clo.method.online.prompt`) and answers with at most
``max_actions_per_call`` actions, which run open-loop until the next call.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from clo.llm import LLMClient, SessionStopped
from clo.method.online.answers import AnswerError, parse_actions
from clo.method.online.prompt import INSTRUCTION_SLOT, step_content, step_text
from clo.obs.builder import BuiltObservation
from clo.protocols import ControllerError


class OnlineController:
    """One episode's model session as a controller. ``settings``: ``cfg.method`` of method=online
    (``max_actions_per_call``, ``history_turns``, ``max_bad_answers``, ``max_parts``, ``images``)."""

    phase = "online"

    def __init__(self, client: LLMClient, system_template: str, settings, horizon: int, case_id: str):
        self.client, self.system_template, self.settings = client, system_template, settings
        self.horizon, self.case_id = int(horizon), case_id
        self.system = system_template
        self.policy_s = 0.0               # time waiting for the model
        self.fetch_counts: dict = {}      # the model reads no lazy field itself
        self.history: list[tuple[str, str]] = []  # (user text, assistant text) of earlier calls
        self.executed = "Episode start: nothing executed yet."
        self._queue: deque = deque()
        self._steps = 0

    def start(self, instruction: str) -> None:
        self.system = self.system_template.replace(INSTRUCTION_SLOT, instruction)
        self.client.log_event({"event": "session_start", "case_id": self.case_id, "instruction": instruction})

    def reset(self, obs: BuiltObservation) -> None:
        pass

    def act(self, obs: BuiltObservation) -> np.ndarray:
        if not self._queue:
            try:
                self._queue.extend(self._ask(obs))
            except SessionStopped as stop:
                if stop.fatal:
                    raise
                raise ControllerError("llm_stopped", stop.reason) from None
        self._steps += 1
        return self._queue.popleft()

    def close(self) -> None:
        pass

    def _ask(self, obs: BuiltObservation) -> np.ndarray:
        """The next action sequence; an unusable answer is told to the model, which answers again
        on a fresh observation of the same state, up to ``max_bad_answers`` in a row."""
        s = self.settings
        bad_answers = 0
        while True:
            text = step_text(self._steps, self.horizon, self.executed, obs, int(s.max_parts))
            comp = self.client.complete(self._messages(text, step_content(text, obs, s.images)))
            self.policy_s += comp.latency_s
            self.history.append((text, comp.content))
            try:
                actions = parse_actions(comp.content, int(s.max_actions_per_call))
            except AnswerError as err:
                bad_answers += 1
                self.executed = f"Your last answer was NOT executed: {err}."
                if bad_answers >= int(s.max_bad_answers):
                    raise ControllerError("online_answer", f"{bad_answers} unusable answers in a row; "
                                          f"last: {err}", at_step=False) from None
                obs = obs.renewed()
                continue
            first, n = self._steps, len(actions)
            self.executed = f"Your last {n} actions were executed (steps {first}-{first + n - 1})."
            return actions

    def _messages(self, text: str, content) -> list[dict]:
        """System prompt, the last ``history_turns`` exchanges, this call's content (the history
        keeps the text only)."""
        turns = int(self.settings.history_turns)
        messages = [{"role": "system", "content": self.system}]
        for u, a in self.history[-turns:] if turns > 0 else []:
            messages += [{"role": "user", "content": u}, {"role": "assistant", "content": a}]
        messages.append({"role": "user", "content": content})
        return messages
