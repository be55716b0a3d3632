"""The session transcript (``calls.jsonl``): one JSON record per event, appended and flushed at
once, with every secret replaced by ``[REDACTED]``."""
from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterable, Optional


class Redactor:
    """Replaces each secret (at least 4 characters long) in a text."""

    def __init__(self, secrets: Iterable[Optional[str]]):
        self.secrets = [s for s in secrets if s and len(s) >= 4]

    def __call__(self, text: str) -> str:
        for secret in self.secrets:
            text = text.replace(secret, "[REDACTED]")
        return text


class Transcript:
    def __init__(self, path: Optional[Path], session: str, redact: Redactor):
        self.path = Path(path) if path else None
        self.session = session
        self.redact = redact

    def write(self, record: dict) -> None:
        """Append one record (time and session added in front); nothing when there is no path."""
        if self.path is None:
            return
        record = {"time": datetime.now(timezone.utc).isoformat(timespec="milliseconds"),
                  "session": self.session, **record}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as f:
            f.write(self.redact(json.dumps(record, default=str)) + "\n")
