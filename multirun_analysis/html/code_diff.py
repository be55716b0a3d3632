"""The selected policy's files and a unified diff against its parent generation, and each revised
generation's diff against the one it was revised from (``difflib``)."""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path

from .run_data import gen_dir

MAX_FILE_CHARS = 200_000  # a file longer than this is shown truncated
TEXT_SUFFIXES = {".py", ".json", ".md", ".txt", ".yaml", ".yml", ".toml", ".cfg"}


@dataclass
class DiffLine:
    kind: str    # "add", "del", "hunk", "file", "ctx"
    text: str


@dataclass
class PolicyFile:
    path: str                     # relative to policy/
    text: str
    status: str = "unchanged"     # "added", "changed", "unchanged", "removed"
    diff: list[DiffLine] = field(default_factory=list)


def policy_files(policy_dir: Path) -> dict[str, str]:
    """Text files of a policy package by relative path (caches and binaries left out)."""
    out: dict[str, str] = {}
    if not policy_dir.is_dir():
        return out
    for p in sorted(policy_dir.rglob("*")):
        if not p.is_file() or "__pycache__" in p.parts or p.suffix not in TEXT_SUFFIXES:
            continue
        try:
            text = p.read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        out[str(p.relative_to(policy_dir))] = text[:MAX_FILE_CHARS]
    return out


def classify(lines: list[str]) -> list[DiffLine]:
    """``difflib.unified_diff`` output as typed lines for the template to colour."""
    out = []
    for line in lines:
        line = line.rstrip("\n")
        if line.startswith(("+++", "---")):
            kind = "file"
        elif line.startswith("@@"):
            kind = "hunk"
        elif line.startswith("+"):
            kind = "add"
        elif line.startswith("-"):
            kind = "del"
        else:
            kind = "ctx"
        out.append(DiffLine(kind, line))
    return out


def diff_files(new: dict[str, str], old: dict[str, str] | None, new_label: str, old_label: str) -> list[PolicyFile]:
    """Every file of ``new`` (and those ``old`` had and ``new`` dropped) with its diff against ``old``;
    no diffs when there is no parent (``old`` None)."""
    files = []
    for path in sorted(set(new) | set(old or {}), key=lambda p: (p != "policy.py", not p.endswith(".py"), p)):
        text = new.get(path)
        if old is None:
            files.append(PolicyFile(path, text or ""))
            continue
        before = old.get(path)
        status = ("removed" if text is None else "added" if before is None
                  else "unchanged" if before == text else "changed")
        lines = difflib.unified_diff((before or "").splitlines(keepends=True), (text or "").splitlines(keepends=True),
                                     fromfile=f"{old_label}/{path}", tofile=f"{new_label}/{path}")
        files.append(PolicyFile(path, text or "", status, classify(list(lines))))
    return files


def selected_code(run_dir: Path, selected: int | None, parent: int | None) -> list[PolicyFile]:
    """The selected generation's policy files, diffed against ``parent``'s (none when it has no parent)."""
    if selected is None:
        return []
    new = policy_files(gen_dir(run_dir, selected) / "policy")
    if not new:
        new = policy_files(run_dir / "selected" / "policy")
    old = policy_files(gen_dir(run_dir, parent) / "policy") if parent is not None else {}
    return diff_files(new, old or None, f"g{selected:02d}", f"g{parent:02d}" if parent is not None else "")


@dataclass
class Revision:
    generation: int
    parent: int
    files: list[PolicyFile]       # the files that changed (added, changed, removed)


def revisions(run_dir: Path, parents: dict[int, int | None]) -> list[Revision]:
    """For every generation with a parent (``parents``: generation -> parent), its changed files
    against the parent's package; a generation byte-identical to its parent has none."""
    out = []
    for g, p in sorted(parents.items()):
        new, old = policy_files(gen_dir(run_dir, g) / "policy"), policy_files(gen_dir(run_dir, p) / "policy") \
            if p is not None else {}
        if p is None or not new or not old:
            continue
        changed = [f for f in diff_files(new, old, f"g{g:02d}", f"g{p:02d}") if f.status != "unchanged"]
        out.append(Revision(g, p, changed))
    return out
