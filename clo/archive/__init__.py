"""The software archive: frozen implementations from source tasks, read-only for later agents.

An archive version is one writer's (model and agent) and one replicate's:
``<archive_root>/<writer>/r<replicate>/`` (``archive_dir``; ``clo.config.archive_writer``). Its
``initial4/`` holds the first executable policy of each source task and ``best4/`` the
Validation-selected one; each has ``manifest.json`` and ``<Task>/policy/``. Source replicate r
exports to version r and transfer replicate r reads it, so transfer replicates are independent. Exports are serialised with a file lock so parallel sweep jobs can share it.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import shutil
import time
from contextlib import contextmanager
from pathlib import Path

from clo.errors import UserError

KINDS = ("initial4", "best4")
#: the command that builds an archive version: the source tasks, run by its writer for its replicate
BUILD_HINT = ("clo -m experiment=table1_source {writer}replicate={replicate}  (or only the missing tasks: "
              "clo -m task={tasks} obs=full ref=none {writer}replicate={replicate})")


class ArchiveMissing(UserError, RuntimeError):
    pass


def tree_digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(Path(root).rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts:
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


@contextmanager
def _locked(archive: Path):
    archive.mkdir(parents=True, exist_ok=True)
    with open(archive / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def read_manifest(archive: Path) -> dict:
    p = Path(archive) / "manifest.json"
    return json.loads(p.read_text()) if p.exists() else {"tasks": {}}


def policy_path(archive: Path, task: str) -> Path:
    """Where a task's frozen policy package lives in an archive."""
    return Path(archive) / task / "policy"


#: the keys of an export record that name who wrote it; one archive version has one writer
WRITER_KEYS = ("model", "model_string", "agent")


class ArchiveConflict(RuntimeError):
    pass


def writer_of(record: dict) -> dict:
    """Who wrote an export record: its model, model string and agent."""
    return {k: record.get(k) for k in WRITER_KEYS}


def writers(manifest: dict) -> list[dict]:
    """The distinct writers (model, model string, agent) of a manifest's implementations."""
    found = []
    for entry in manifest["tasks"].values():
        writer = writer_of(entry)
        if writer not in found:
            found.append(writer)
    return found


def export(archive: Path, task: str, policy_dir: Path, record: dict) -> dict:
    """Copy a frozen policy package into the archive and update its manifest. An archive version
    holds one writer's implementations: exporting another model's or agent's is an error."""
    archive = Path(archive)
    with _locked(archive):
        writer = writer_of(record)
        others = [w for w in writers(read_manifest(archive)) if w != writer]
        if others:
            raise ArchiveConflict(
                f"the archive {archive} holds implementations written by {others[0]}; this run "
                f"({writer}) would mix its own into them. Leave archive_dir at its default (one version "
                f"per model and agent) or point archive_dir/archive_root elsewhere.")
        dst = policy_path(archive, task)
        shutil.rmtree(dst, ignore_errors=True)
        shutil.copytree(policy_dir, dst, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        manifest = read_manifest(archive)
        manifest["tasks"][task] = {**record, "digest": tree_digest(dst), "exported_at": time.time()}
        manifest["version"] = hashlib.sha256(json.dumps(
            {t: v["digest"] for t, v in sorted(manifest["tasks"].items())}).encode()).hexdigest()[:16]
        tmp = archive / "manifest.json.tmp"
        tmp.write_text(json.dumps(manifest, indent=1))
        tmp.replace(archive / "manifest.json")
    return manifest


def require(archive: Path, ref_name: str, source_tasks: list[str]) -> dict:
    """The manifest of an archive that a ref= option reads, or a clear error naming how to build it."""
    manifest = read_manifest(Path(archive))
    if not manifest["tasks"]:
        raise ArchiveMissing(
            f"ref={ref_name} reads the archive {archive}, which has no implementations yet. Build it first "
            f"by running the source tasks with the model, agent and replicate that wrote it: "
            + BUILD_HINT.format(tasks=",".join(source_tasks), writer="model=... agent=... ", replicate="R"))
    return manifest
