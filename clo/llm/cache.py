"""The response cache, keyed by a hash of the request, and its replay (responses from it only)."""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Callable, Optional


def request_key(model: str, messages: list, tools: Optional[list], params: dict, seed: Any) -> str:
    blob = json.dumps({"model": model, "messages": messages, "tools": tools, "params": params,
                       "seed": seed}, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


class ResponseCache:
    """``root/ab/<sha256>.json`` = {"key", "model", "responses": [...]} (one entry per occurrence)."""

    def __init__(self, root: Path, redact: Callable[[str], str]):
        self.root = Path(root)
        self.redact = redact

    def _path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.json"

    def get(self, key: str, occurrence: int) -> Optional[dict]:
        """The response to the ``occurrence``-th identical request (the last one past the end)."""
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


class Replay:
    """Serves a session's responses from a cache in the order they were recorded."""

    def __init__(self, cache: ResponseCache):
        self.cache = cache
        self._served: dict[str, int] = {}

    def next(self, key: str) -> Optional[dict]:
        n = self._served.get(key, 0)
        hit = self.cache.get(key, n)
        if hit is not None:
            self._served[key] = n + 1
        return hit
