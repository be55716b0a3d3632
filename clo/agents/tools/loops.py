"""Noticing a scaffold's loop: the same action failing the same way again and again.

Both scaffolds report each failed action (what was done, how it failed) to a :class:`LoopWatch`.
The third time the same action fails the same way, the model is told plainly what went wrong and
what to do instead; when it repeats the action once more, the session ends
(``SessionStopped`` kind ``loop``) rather than spend the budget. Both moments are transcript
records, ``loop_noticed`` and ``loop_ended``.
"""
from __future__ import annotations

from collections import Counter
from typing import Callable

from clo.llm import SessionStopped

NOTICE_AT = 3  # the model is told at the third identical failure
END_AT = 4     # and the session ends at the fourth


def _first_line(text: str, n: int = 200) -> str:
    lines = [line.strip() for line in str(text).strip().splitlines() if line.strip()]
    line = lines[0] if lines else ""
    return line if len(line) <= n else line[:n] + "..."


def _short(text: str, n: int = 2000) -> str:
    return text if len(text) <= n else text[:n] + f"... [{len(text) - n} more characters]"


class LoopWatch:
    """Counts failed actions by (action, failure); ``log`` receives the transcript records."""

    def __init__(self, log: Callable[[dict], None]):
        self.log = log
        self.counts: Counter = Counter()

    def failed(self, action: str, failure: str, what: str, hint: str) -> str:
        """Account one failure of ``action`` (``what`` names it for the model); the text to add
        to the failure's feedback ('' when none). Raises SessionStopped once the loop goes on."""
        self.counts[(action, failure)] += 1
        n = self.counts[(action, failure)]
        record = {"action": _short(action), "failure": _short(failure), "count": n}
        if n == NOTICE_AT:
            message = (f"Note: this is the {NOTICE_AT}rd time {what} failed the same way "
                       f"({_first_line(failure)}). Repeating it will not work. {hint}")
            self.log({"event": "loop_noticed", **record, "message": message})
            return "\n\n" + message
        if n >= END_AT:
            reason = (f"{what} failed the same way {n} times ({_first_line(failure)}), also after the model "
                      "was told; the session ends early rather than spend its budget")
            self.log({"event": "loop_ended", **record, "reason": reason})
            raise SessionStopped(reason, "loop")
        return ""
