"""if/elif statement counts of archived policy implementations (``ARCHIVE/<Task>/policy``)."""

from __future__ import annotations

import ast
import os
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from .catalog import task_order
from .render import Table


@dataclass(frozen=True)
class BranchCount:
    ifs: int = 0
    elifs: int = 0
    files: int = 0
    parse_errors: int = 0

    @property
    def total(self) -> int:
        return self.ifs + self.elifs

    def __add__(self, other: BranchCount) -> BranchCount:
        return BranchCount(self.ifs + other.ifs, self.elifs + other.elifs,
                           self.files + other.files, self.parse_errors + other.parse_errors)


def count_source(source: str) -> BranchCount:
    """``if`` and ``elif`` statements in Python source (conditional expressions and
    comprehension filters are not statements and do not count; neither does text in strings
    or comments). Raises SyntaxError for code that does not parse."""
    tree = ast.parse(source)
    lines = source.splitlines()
    ifs = elifs = 0
    for node in ast.walk(tree):
        if isinstance(node, ast.If):
            line = lines[node.lineno - 1] if node.lineno - 1 < len(lines) else ""
            if line[node.col_offset:].startswith("elif"):
                elifs += 1
            else:
                ifs += 1
    return BranchCount(ifs=ifs, elifs=elifs)


def count_file(path: Path) -> BranchCount:
    try:
        got = count_source(path.read_text(encoding="utf-8"))
    except (SyntaxError, UnicodeDecodeError, ValueError):
        return BranchCount(files=1, parse_errors=1)
    return got + BranchCount(files=1)


def is_test_file(rel: Path) -> bool:
    """test_*.py, *_test.py, or anything below a ``tests`` directory."""
    return (rel.name.startswith("test_") or rel.name.endswith("_test.py")
            or "tests" in rel.parts[:-1])


def implementation_files(root: Path) -> list[Path]:
    """All .py files of one implementation below ``root``, tests excluded."""
    files: list[Path] = []
    for dirpath, dirnames, names in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
        for n in sorted(names):
            p = Path(dirpath) / n
            if n.endswith(".py") and not is_test_file(p.relative_to(root)):
                files.append(p)
    return files


def count_implementation(root: Path) -> BranchCount:
    total = BranchCount()
    for p in implementation_files(root):
        total = total + count_file(p)
    return total


def archive_implementations(archive: Path) -> dict[str, Path]:
    """Task name -> policy dir for ``ARCHIVE/<Task>/policy`` (a dir without ``policy/``
    holding .py files directly counts as the implementation itself)."""
    found: dict[str, Path] = {}
    if not archive.is_dir():
        return found
    for child in sorted(archive.iterdir()):
        if not child.is_dir() or child.name.startswith((".", "_")):
            continue
        policy = child / "policy"
        if policy.is_dir():
            found[child.name] = policy
        elif any(child.glob("*.py")):
            found[child.name] = child
    return {t: found[t] for t in task_order(found)}


def count_archive(archive: Path) -> dict[str, BranchCount]:
    return {task: count_implementation(p) for task, p in archive_implementations(archive).items()}


def _label(archive: Path, all_archives: list[Path]) -> str:
    """The archive's name, or where several share it, its path below their common folder
    (``r0/best4``, ``r1/best4``)."""
    names = [a.name for a in all_archives]
    if names.count(archive.name) == 1:
        return archive.name
    common = Path(os.path.commonpath([str(a) for a in all_archives]))
    return str(archive.relative_to(common)) if archive != common else str(archive)


def branch_table(archives: list[Path], notes: list[str] | None = None) -> Table | None:
    """One row per archived implementation and a total per archive; None when none found."""
    rows: list[list[str]] = []
    records: list[dict[str, object]] = []
    rules: set[int] = set()
    for archive in archives:
        counts = count_archive(archive)
        if notes is not None and not (archive / "manifest.json").is_file() and archive.is_dir():
            notes.append(f"{archive}: no manifest.json (counted anyway)")
        if not counts:
            if notes is not None:
                notes.append(f"{archive}: no implementations found (expected <Task>/policy/)")
            continue
        label = _label(archive, archives)
        if rows:
            rules.add(len(rows))
        total = BranchCount()
        for task, c in [*counts.items(), ("Total", None)]:
            if c is None:
                c = total
            else:
                total = total + c
            rows.append([label, task, str(c.files), str(c.ifs), str(c.elifs), str(c.total)])
            records.append({"archive": label, "implementation": task, "files": c.files,
                            "if": c.ifs, "elif": c.elifs, "if_elif": c.total,
                            "parse_errors": c.parse_errors})
            if c.parse_errors and task != "Total" and notes is not None:
                notes.append(f"{archive}/{task}: {c.parse_errors} file(s) did not parse")
    if not rows:
        return None
    return Table(
        name="branch_counts",
        caption="if/elif statements per archived implementation (test files excluded).",
        header=["Archive", "Implementation", "Files", "if", "elif", "if/elif"],
        rows=rows,
        data=pd.DataFrame(records),
        align="llrrrr",
        rules_before=rules,
        notes=["Counted with Python's ast: if and elif statements in all .py files of the "
               "implementation, excluding test_*.py, *_test.py and tests/ directories; "
               "conditional expressions and comprehension filters are not counted."],
    )
