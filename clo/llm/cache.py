"""The response cache, keyed by a hash of the request, and its replay (responses from it only).

A request that recurs within a run (a later session asking exactly what an earlier one asked) gets
its 1st, 2nd, ... recorded answer: each answer is stored with its *occurrence*, how many times the
run had already been answered that request, and the run's name (its directory's, which a sweep's
replay elsewhere keeps). The run's counter (:class:`Occurrences`, ``llm/occurrences.json``) spans
all its sessions, recording and replaying alike; on resume the method puts it back to the last
completed generation's (method=online: the last finished episode's), as it does the agent's
memory, so a redone generation asks again as its first attempt did.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any, Callable, Optional

OCCURRENCES = "occurrences.json"  # the run's counter, beside its calls.jsonl


def request_key(model: str, messages: list, tools: Optional[list], params: dict, seed: Any) -> str:
    blob = json.dumps({"model": model, "messages": messages, "tools": tools, "params": params,
                       "seed": seed}, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def _write_json(path: Path, data: Any, redact: Callable[[str], str] = str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(redact(json.dumps(data, indent=1, default=str)))
    os.replace(tmp, path)


class Occurrences:
    """How many times this run has been answered each request (key -> n), kept in ``path``
    (None: in memory only); ``run`` names the run in the cache entries it records."""

    def __init__(self, path: Optional[Path], run: str = ""):
        self.path, self.run = (Path(path) if path else None), run
        self.counts: dict[str, int] = json.loads(self.path.read_text()) if self.path and self.path.exists() else {}

    def of(self, key: str) -> int:
        return self.counts.get(key, 0)

    def advance(self, key: str) -> None:
        self.counts[key] = self.of(key) + 1
        if self.path is not None:
            _write_json(self.path, self.counts)


def snapshot_occurrences(llm_dir: Path, to: Path) -> None:
    """Keep the run's counter as it is now (a completed generation's, a finished episode's) in ``to``."""
    _copy_or_remove(Path(llm_dir) / OCCURRENCES, Path(to))


def restore_occurrences(llm_dir: Path, snapshot: Optional[Path]) -> None:
    """Put the run's counter back to ``snapshot`` (None or missing: nothing asked yet), on resume."""
    _copy_or_remove(Path(snapshot) if snapshot else None, Path(llm_dir) / OCCURRENCES)


def _copy_or_remove(src: Optional[Path], dst: Path) -> None:
    if src is not None and src.is_file():
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
    else:
        dst.unlink(missing_ok=True)


class ResponseCache:
    """``root/ab/<sha256>.json`` = {"key", "model", "responses": [...]} (one entry per answer, with
    its ``occurrence`` and ``run``)."""

    def __init__(self, root: Path, redact: Callable[[str], str]):
        self.root = Path(root)
        self.redact = redact

    def _path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.json"

    def get(self, key: str, occurrence: int, run: str = "") -> Optional[dict]:
        """The answer to the ``occurrence``-th identical request of run ``run`` (of any run where
        ``run`` recorded none; the latest such answer, a redone generation's); None past the
        recorded occurrences (the replay differs from the recording). Entries recorded without an
        occurrence are served by position, the last one past the end."""
        p = self._path(key)
        responses = json.loads(p.read_text())["responses"] if p.exists() else []
        if responses and "occurrence" not in responses[0]:
            return responses[min(occurrence, len(responses) - 1)]
        same = [r for r in responses if r.get("occurrence") == occurrence]
        hit = [r for r in same if r.get("run") == run] or same
        return hit[-1] if hit else None

    def put(self, key: str, model: str, response: dict, occurrence: int = 0, run: str = "") -> None:
        p = self._path(key)
        data = json.loads(p.read_text()) if p.exists() else {"key": key, "model": model, "responses": []}
        data["responses"].append({**response, "occurrence": occurrence, "run": run})
        _write_json(p, data, self.redact)


class Replay:
    """Serves a run's responses from a cache in the order they were recorded."""

    def __init__(self, cache: ResponseCache, occurrences: Occurrences):
        self.cache, self.occurrences = cache, occurrences

    def next(self, key: str) -> Optional[dict]:
        hit = self.cache.get(key, self.occurrences.of(key), self.occurrences.run)
        if hit is not None:
            self.occurrences.advance(key)
        return hit
