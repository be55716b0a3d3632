"""Keeping an agent session inside the model's context window (both scaffolds).

Before every request the history is counted (litellm's ``token_counter``; about 3 characters a
token when it cannot count). When it would not leave room for the answer in the window
(``model.client.context_window``, else litellm's ``max_input_tokens`` for the model), older turns
are condensed in place: in every turn but the latest, tool outputs, code blocks (superseded policy
versions) and long texts keep only a short head; when that is not enough, the oldest turns are left
out. The system prompt, the task message (instruction, interface, the policy being revised, the
feedback) and the latest turn are always sent; the task message then ends with a note holding the
current ``policy/policy.py``. A condensation frees half the room the history may take, so the
prefix stays the same for a while (a server's prompt cache keeps working). A request the provider
still rejects as too long (its tokenizer counts more; the client has logged that rejection) is
condensed to 3/4 of what was sent and sent again; a replay that misses the cache does the same,
so it finds the answer the recorded run got after its rejection. Each condensation is a ``context_condensed``
record: why, what was elided, tokens before and after.
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, Callable, Optional

from clo.llm import SessionStopped
from clo.llm.backend import load_litellm
from clo.llm.transcript import elide_images

#: the keys of a message that are sent to the provider
SENT_KEYS = ("role", "content", "tool_calls", "tool_call_id", "name")
LONG = 400            # characters: longer texts of older turns are elided
HEAD = 200            # characters of an elided text that stay
CHARS_PER_TOKEN = 3   # the estimate when litellm cannot count (on the safe side)
IMAGE_TOKENS = 1500   # the estimate of one image when litellm cannot count
NOTE_POLICY_CHARS = 8000  # a longer policy/policy.py is named in the note, not shown
REJECTIONS = 2        # provider rejections of one request condensed and sent again
#: the stops a request is condensed and sent again after (the record's cause): a replay misses
#: where the recorded run was rejected, and condensing the same way finds the recorded answer
RESENT = {"context_window": "provider_rejected", "replay_miss": "replay_miss"}
MARK = "characters elided to fit the context window]"
_FENCE = re.compile(r"```[^\n`]*\n.*?```", re.DOTALL)


def sent(messages: list[dict]) -> list[dict]:
    return [{k: v for k, v in m.items() if k in SENT_KEYS} for m in messages]


def count_tokens(model: str, messages: list[dict], tools: Optional[list] = None) -> int:
    """The prompt tokens of ``messages`` (as sent) and ``tools``."""
    messages = sent(messages)
    try:
        return int(load_litellm().token_counter(model=model, messages=messages, tools=tools))
    except Exception:  # noqa: BLE001 - an unknown tokenizer or content: estimate
        text = json.dumps([messages, tools], default=str)
        return len(elide_images(text)) // CHARS_PER_TOKEN + IMAGE_TOKENS * text.count("data:image/")


def window_tokens(client: Any) -> Optional[int]:
    """The model's context window: ``model.client.context_window``, else litellm's model info."""
    explicit = getattr(client.options, "context_window", None)
    if explicit:
        return int(explicit)
    try:
        info = load_litellm().get_model_info(client.model) or {}
    except Exception:  # noqa: BLE001 - a model litellm does not know
        return None
    return int(info.get("max_input_tokens") or 0) or None


def answer_tokens(client: Any, window: int) -> int:
    """The tokens kept free for the answer: the request's max_tokens, at most a quarter of the window."""
    litellm = load_litellm()
    params = client.pricing.request_params(litellm)
    asked = params.get("max_tokens") or params.get("max_completion_tokens") or client.pricing.max_tokens(litellm)
    return min(int(asked), window // 4)


def _cut(text: str) -> str:
    return text if len(text) <= LONG else f"{text[:HEAD]}\n[... {len(text) - HEAD} {MARK}"


def _cut_code(text: str) -> str:
    """Each long fenced block as its first line and a marker (earlier policy versions, heredocs)."""
    def short(m: re.Match) -> str:
        block = m.group(0)
        if len(block) <= LONG:
            return block
        lines = block.split("\n")
        head = "\n".join(lines[:2])[:HEAD]
        return f"{head}\n[... {len(block) - len(head)} {MARK}\n```"
    return _cut(_FENCE.sub(short, text)) if len(text) > LONG else text


def _cut_arguments(arguments: Any) -> Any:
    if not isinstance(arguments, str) or len(arguments) <= LONG:
        return arguments
    try:
        args = json.loads(arguments)
    except ValueError:
        return _cut(arguments)
    if not isinstance(args, dict):
        return _cut(arguments)
    return json.dumps({k: _cut(v) if isinstance(v, str) else v for k, v in args.items()})


class Window:
    """One session's window: ``fit`` before each request, ``rejected`` when the provider says it is too long."""

    def __init__(self, client: Any, policy_file: Path, tools: Optional[list] = None):
        self.model, self.tools, self.policy_file = client.model, tools, Path(policy_file)
        self.window = window_tokens(client)
        self.budget = None if self.window is None else \
            self.window - answer_tokens(client, self.window) - self.window // 20
        self.left_out = 0                 # turns of this session no longer sent
        self._task: Optional[dict] = None  # the task message as the scaffold wrote it

    def count(self, messages: list[dict]) -> int:
        return count_tokens(self.model, messages, self.tools)

    def send(self, messages: list[dict], call: Callable[[list[dict]], Any], log: Callable[[dict], None]) -> Any:
        """``call(messages)`` once they fit (condensed in place); again, condensed further, when
        the provider rejects them as too long."""
        for attempt in range(REJECTIONS + 1):
            record = self.fit(messages)
            if record:
                log(record)
            try:
                return call(messages)
            except SessionStopped as exc:
                if exc.kind not in RESENT or attempt == REJECTIONS:
                    raise
                try:
                    record = self.rejected(messages, RESENT[exc.kind])
                except SessionStopped:
                    record = None
                if record is None:
                    raise
                log(record)
        raise AssertionError("unreachable")

    def fit(self, messages: list[dict]) -> Optional[dict]:
        """Condense ``messages`` in place when they would overflow the window; the record, or None."""
        if self.budget is None:
            return None
        before = self.count(messages)
        return self._condense(messages, before, "window") if before > self.budget else None

    def rejected(self, messages: list[dict], cause: str = "provider_rejected") -> Optional[dict]:
        """The provider refused ``messages``: condense them to 3/4 of their size (None: nothing left to condense)."""
        n = self.count(messages)
        self.budget = min(self.budget or n, n * 3 // 4)
        if len(messages) <= 2:
            return None
        record = self._condense(messages, n, cause)
        return record if record["tokens_after"] < n else None

    # ------------------------------------------------------------------ condensing
    def _condense(self, messages: list[dict], before: int, cause: str) -> dict:
        if self._task is None:
            self._task = messages[1]
        groups = _groups(messages[2:])
        elided: list[str] = []
        old = [[self._elide(m, self.left_out + i + 1, elided) for m in g] for i, g in enumerate(groups[:-1])]
        latest = groups[-1] if groups else []
        task = self._noted(self.left_out, latest)
        target = self.budget - (self.budget - self.count([messages[0], task])) // 2  # half the room is freed
        dropped = 0
        while True:
            task = self._noted(self.left_out + dropped, latest)
            candidate = [messages[0], task, *[m for g in old for m in g], *latest]
            after = self.count(candidate)
            if after <= target or not old:
                break
            old.pop(0)
            dropped += 1
        if after > self.budget and latest:
            latest = [self._elide(m, self.left_out + dropped + len(old) + 1, elided) for m in latest]
            candidate = [messages[0], task, *[m for g in old for m in g], *latest]
            after = self.count(candidate)
        if after > self.budget:
            raise SessionStopped(
                f"{self.model}: even condensed, the session needs {after} prompt tokens, more than the "
                f"{self.budget} its context window ({self.window or 'unknown'} tokens) leaves with the answer's "
                "share kept free; use a model with a larger window, set model.client.context_window if the "
                "model has more, lower model.params.max_tokens, or turn images off (agent.train_images=false)",
                "context_window")
        self.left_out += dropped
        messages[:] = candidate
        return {"event": "context_condensed", "cause": cause, "window": self.window, "budget": self.budget,
                "tokens_before": before, "tokens_after": after, "turns_left_out": dropped,
                "turns_left_out_total": self.left_out, "elided": elided}

    def _elide(self, message: dict, turn: int, elided: list[str]) -> dict:
        m = dict(message)
        what = {"assistant": "answer", "tool": "tool output", "user": "feedback"}.get(m.get("role"), m.get("role"))
        cut = _cut_code if m.get("role") == "assistant" else _cut
        content = m.get("content")
        if isinstance(content, str):
            m["content"] = cut(content)
        elif isinstance(content, list):
            m["content"] = [{"type": "text", "text": cut(p.get("text", ""))} if p.get("type") == "text"
                            else {"type": "text", "text": "[an image, elided to fit the context window]"}
                            for p in content]
        if m.get("tool_calls"):
            m["tool_calls"] = [{**tc, "function": {**tc["function"],
                                                   "arguments": _cut_arguments(tc["function"].get("arguments"))}}
                               for tc in m["tool_calls"]]
        n = len(json.dumps(sent([message]), default=str)) - len(json.dumps(sent([m]), default=str))
        if n > 0:
            elided.append(f"turn {turn}: {what} ({n} characters)")
        return m

    def _noted(self, left_out: int, latest: list[dict]) -> dict:
        """The task message with the note on what was condensed and the current policy/policy.py
        (named only, when the latest turn shows it whole)."""
        try:
            code = self.policy_file.read_text()
        except (OSError, UnicodeDecodeError):
            code = None
        if code is None:
            policy = "policy/policy.py does not exist yet."
        elif code.strip() and any(code.strip() in t for m in latest for t in _texts(m)):
            policy = "policy/policy.py holds the version of the latest turn, below."
        elif len(code) > NOTE_POLICY_CHARS:
            policy = f"policy/policy.py now holds {len(code)} characters (read the file to see them)."
        else:
            policy = f"policy/policy.py now holds:\n```python\n{code.rstrip()}\n```"
        window = f" ({self.window} tokens)" if self.window else ""
        note = (f"[Note: to fit the model's context window{window}, earlier turns of this session were "
                f"condensed: {left_out} left out, long outputs and earlier code versions of the rest shortened. "
                f"{policy}]")
        task = dict(self._task)
        content = task.get("content")
        task["content"] = [*content, {"type": "text", "text": note}] if isinstance(content, list) \
            else f"{content}\n\n{note}"
        return task


def _texts(message: dict) -> list[str]:
    """The texts of a message: its content and the string arguments of its tool calls."""
    content = message.get("content")
    out = [p.get("text", "") for p in content if isinstance(p, dict)] if isinstance(content, list) else [content or ""]
    for tc in message.get("tool_calls") or []:
        try:
            args = json.loads(tc["function"].get("arguments") or "{}")
        except (TypeError, ValueError):
            continue
        out += [v for v in args.values() if isinstance(v, str)] if isinstance(args, dict) else []
    return out


def _groups(messages: list[dict]) -> list[list[dict]]:
    """The turns: each assistant message with the tool outputs and feedback that follow it."""
    groups: list[list[dict]] = []
    for m in messages:
        if m.get("role") == "assistant" or not groups:
            groups.append([])
        groups[-1].append(m)
    return groups
