"""The session transcript (``calls.jsonl``): one JSON record per event, appended and flushed at
once, with every secret replaced by ``[REDACTED]`` and every base64 image data URL (image content
parts) shortened to its length and hash (the images are files of the workspace)."""
from __future__ import annotations

import hashlib
import json
import re
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterable, Optional


DATA_URL = re.compile(r"data:image/([a-z]+);base64,([A-Za-z0-9+/=]{64,})")


def elide_images(text: str) -> str:
    """Each base64 image data URL in ``text`` as ``data:image/<type>;base64,[<n> chars sha256 <h>]``."""
    def short(m: re.Match) -> str:
        digest = hashlib.sha256(m.group(2).encode()).hexdigest()[:16]
        return f"data:image/{m.group(1)};base64,[{len(m.group(2))} chars sha256 {digest}]"
    return DATA_URL.sub(short, text)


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
            f.write(elide_images(self.redact(json.dumps(record, default=str))) + "\n")
