"""What a run page shows, read from one run directory and its rows of the tidy frame.

Everything here reads files the run wrote (run.json, results.parquet rows, generations/gNN/*,
test/gNN_episodes.json); nothing is simulated or executed.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import pandas as pd

from clo.method.candidates import Candidate, improvement_parent

from ..usage import USAGE

GEN_DIR = "generations"
CANDIDATE_FIELDS = {f.name for f in fields(Candidate)}  # what a complete candidate.json holds
_LABEL = re.compile(r"^g(\d+) (train|val|test)$")
SPLIT_NAMES = {"train": "Train", "val": "Validation", "test": "Test"}


def read_json(path: Path, default: Any = None) -> Any:
    """A JSON file's content, or ``default`` when it is missing or unreadable."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return default


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """The JSON objects of a .jsonl file (unreadable lines skipped)."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError:
        return []
    out = []
    for line in lines:
        try:
            entry = json.loads(line)
        except ValueError:
            continue
        if isinstance(entry, dict):
            out.append(entry)
    return out


def gen_dir(run_dir: Path, g: int) -> Path:
    return run_dir / GEN_DIR / f"g{g:02d}"


@dataclass
class Usage:
    calls: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0

    @property
    def tokens(self) -> int:
        return self.prompt_tokens + self.completion_tokens


@dataclass
class Generation:
    """One row of the timeline."""

    number: int
    train: tuple[int, int] = (0, 0)   # successes, episodes
    val: tuple[int, int] = (0, 0)
    test: tuple[int, int] = (0, 0)
    executable: bool = True
    attempts: int = 1
    selected: bool = False
    first_executable: bool = False
    parent: int | None = None
    reused: list[str] = field(default_factory=list)   # "Train: g1's episodes", "Test: 2 from the episode cache"
    usage: Usage = field(default_factory=Usage)
    notes: list[str] = field(default_factory=list)    # the agent's changelog for this generation


def _counts(rows: pd.DataFrame) -> tuple[int, int]:
    return int(rows["success"].sum()), int(len(rows))


def reuse_notes(meta: dict[str, Any]) -> dict[int, list[str]]:
    """run.json's ``reused_evaluations`` ({"g2 train": "g1 train"}: a byte-identical package's
    episodes reused) and ``episodes_from_cache`` ({"g1 test": 3}: taken from the sweep's episode
    cache), per generation."""
    out: dict[int, list[str]] = {}
    for label, earlier in (meta.get("reused_evaluations") or {}).items():
        m = _LABEL.match(str(label))
        if m:
            src = _LABEL.match(str(earlier))
            who = f"g{src.group(1)}" if src else str(earlier)
            out.setdefault(int(m.group(1)), []).append(
                f"{SPLIT_NAMES[m.group(2)]}: all episodes reused from {who} (byte-identical package)")
    for label, n in (meta.get("episodes_from_cache") or {}).items():
        m = _LABEL.match(str(label))
        if m:
            out.setdefault(int(m.group(1)), []).append(
                f"{SPLIT_NAMES[m.group(2)]}: {n} episode(s) from the sweep's episode cache")
    return out


def generation_usage(rows: pd.DataFrame) -> Usage:
    """One generation's agent-session totals (each Train/Validation row repeats them); for an online
    run's Test rows, the sum of the episodes'."""
    if rows.empty or not set(USAGE) <= set(rows.columns):
        return Usage()
    it = rows[rows["split"].isin(["train", "val"])]
    src = it.head(1) if not it.empty else rows[rows["split"] == "test"]
    tot = src[USAGE].fillna(0).sum()
    return Usage(int(tot["llm_calls"]), int(tot["prompt_tokens"]), int(tot["completion_tokens"]),
                 float(tot["cost_usd"]))


def _candidates(run_dir: Path) -> dict[int, dict[str, Any]]:
    out = {}
    for p in sorted((run_dir / GEN_DIR).glob("g*/candidate.json")):
        data = read_json(p, {})
        if isinstance(data, dict) and isinstance(data.get("generation"), int) and CANDIDATE_FIELDS <= set(data):
            out[data["generation"]] = data
    return out


def recomputed_parent(g: int, candidates: dict[int, dict[str, Any]]) -> int | None:
    """The generation ``g`` was revised from, by clo's own rule
    (``clo.method.candidates.improvement_parent`` over the candidates before ``g``)."""
    best = improvement_parent([Candidate(**{f: c[f] for f in CANDIDATE_FIELDS})
                               for k, c in sorted(candidates.items()) if k < g])
    return best.generation if best is not None else None


def transcript_parent(entries: list[dict[str, Any]]) -> int | None:
    """The ``revise_from`` a generation's transcript records (synth's diagnose step), if any."""
    for e in entries:
        if isinstance(e.get("revise_from"), int):
            return int(e["revise_from"])
    return None


def transcript_notes(entries: list[dict[str, Any]]) -> list[str]:
    """The agent's own account of a generation: the notes given at submit (``session_end``) and
    synth's revise decisions and changes."""
    notes: list[str] = []
    for e in entries:
        if e.get("event") == "session_end":
            head = f"{e.get('kind') or 'session'} session"
            tail = "submitted" if e.get("submitted") else f"not submitted ({e.get('stopped') or 'stopped'})"
            text = f"{head}, {tail}"
            if e.get("notes"):
                text += f": {e['notes']}"
            notes.append(text)
        elif e.get("step") == "revise":
            notes += [str(c) for c in e.get("changes") or []]
            if e.get("decision"):
                notes.append(str(e["decision"]))
        elif e.get("event") == "session_stopped":
            notes.append(f"session stopped: {e.get('kind')}: {e.get('reason')}")
        elif isinstance(e.get("step"), str):  # synth's other steps: their scalar fields
            fields = [f"{k}={v}" for k, v in e.items() if k != "step" and isinstance(v, (str, int, float, bool))]
            notes.append(f"{e['step']}: {', '.join(fields)}" if fields else e["step"])
    return notes


def timeline(run_dir: Path, meta: dict[str, Any], rows: pd.DataFrame) -> list[Generation]:
    """Every generation the run completed, in order, from results rows, candidate.json and run.json."""
    cands = _candidates(run_dir)
    reused = reuse_notes(meta)
    gens = sorted({int(g) for g in rows["generation"] if int(g) > 0} | set(cands))
    out = []
    for g in gens:
        mine = rows[rows["generation"] == g]
        cand = cands.get(g, {})
        entries = read_jsonl(gen_dir(run_dir, g) / "transcript.jsonl")
        parent = transcript_parent(entries)
        out.append(Generation(
            number=g, train=_counts(mine[mine["split"] == "train"]), val=_counts(mine[mine["split"] == "val"]),
            test=_counts(mine[mine["split"] == "test"]), executable=bool(cand.get("executable", True)),
            attempts=int(cand.get("attempts", 1) or 1), selected=meta.get("selected_generation") == g,
            first_executable=meta.get("first_executable_generation") == g,
            parent=parent if parent is not None else (recomputed_parent(g, cands) if g > 1 else None),
            reused=reused.get(g, []), usage=generation_usage(mine), notes=transcript_notes(entries)))
    return out


def policy_changelog(run_dir: Path, g: int | None) -> list[str]:
    """``generations/gNN/policy/changelog.json`` (synth writes one; an LLM agent may)."""
    if g is None:
        return []
    data = read_json(gen_dir(run_dir, g) / "policy" / "changelog.json", [])
    return [str(x) for x in data] if isinstance(data, list) else []
