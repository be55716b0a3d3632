"""Rollout videos of a run: ``multirun_analysis.videos.run_videos`` where it exists, else the MP4s
the episode records name (``runtime.video=true``); copied into the report's assets."""

from __future__ import annotations

import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .run_data import GEN_DIR, read_json


@dataclass
class Video:
    case_id: str
    success: bool
    split: str
    src: str     # relative to the run page


def recorded_videos(run_dir: Path) -> list[dict[str, Any]]:
    """The MP4s named by the run's episode records (generations/gNN/*_episodes.json, test/*_episodes.json)."""
    records = sorted(run_dir.glob(f"{GEN_DIR}/g*/*_episodes.json")) + sorted(run_dir.glob("test/*_episodes.json"))
    out = []
    for path in records:
        data = read_json(path, [])
        for e in data if isinstance(data, list) else []:
            video = e.get("video") if isinstance(e, dict) else None
            if not video:
                continue
            p = Path(video)
            p = p if p.is_absolute() else run_dir / p
            if p.is_file():
                out.append({"case_id": e.get("case_id"), "success": bool(e.get("success")), "path": p,
                            "split": e.get("split") or ""})
    return out


def find_videos(run_dir: Path) -> list[dict[str, Any]]:
    try:
        from multirun_analysis.videos import run_videos  # written by another module; optional
    except ImportError:
        return recorded_videos(run_dir)
    return list(run_videos(run_dir))


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "video"


def copy_videos(run_dir: Path, dest: Path, rel_prefix: str) -> list[Video]:
    """Copy the run's MP4s into ``dest``; the list of videos with their path from the run page."""
    out = []
    for v in find_videos(run_dir):
        src = Path(v["path"])
        if not src.is_file():
            continue
        try:
            rel = src.resolve().relative_to(run_dir.resolve())
            name = _safe("_".join(rel.parts))
        except ValueError:
            name = _safe(src.name)
        dest.mkdir(parents=True, exist_ok=True)
        if not (dest / name).is_file() or (dest / name).stat().st_size != src.stat().st_size:
            shutil.copyfile(src, dest / name)
        out.append(Video(str(v.get("case_id")), bool(v.get("success")), str(v.get("split") or ""),
                         f"{rel_prefix}/{name}"))
    return out
