"""One page per run: timeline, selected code and its diff, changelog, LLM usage, Test grid, videos."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from .code_diff import PolicyFile, Revision, revisions, selected_code
from .media import Video, copy_videos
from .pages import render
from .run_data import Generation, Usage, policy_changelog, read_json, timeline
from .test_grid import TestCase, test_grid

IDENTITY_FIELDS = ("run_id", "task", "task_role", "obs", "ref", "model_label", "agent", "method", "replicate",
                   "experiment", "outcome")


@dataclass
class RunPage:
    title: str
    run_dir: str
    identity: list[tuple[str, str]]
    generations: list[Generation]
    selected: int | None
    parent: int | None
    files: list[PolicyFile]
    changelog: list[str]
    total_usage: Usage
    test_generation: int | None
    cases: list[TestCase]
    videos: dict[str, list[Video]] = field(default_factory=dict)   # split -> videos
    revisions: list[Revision] = field(default_factory=list)        # every generation against its parent
    back: str = "../../report.html"


def _identity(rows: pd.DataFrame, meta: dict[str, Any]) -> list[tuple[str, str]]:
    first = rows.iloc[0]
    out = [(k, str(first[k])) for k in IDENTITY_FIELDS if k in rows.columns and str(first[k]) not in ("", "nan")]
    for key in ("selected_generation", "first_executable_generation", "generations", "wall_s", "case_family"):
        if meta.get(key) is not None:
            out.append((key, str(meta[key])))
    return out


def _total(gens: list[Generation], rows: pd.DataFrame) -> Usage:
    from .run_data import generation_usage

    if (rows["method"] == "online").any():  # an online run's usage is its Test episodes'
        return generation_usage(rows[rows["split"] == "test"])
    tot = Usage()
    for g in gens:
        tot = Usage(tot.calls + g.usage.calls, tot.prompt_tokens + g.usage.prompt_tokens,
                    tot.completion_tokens + g.usage.completion_tokens, tot.cost_usd + g.usage.cost_usd)
    return tot


def _videos(run_dir: Path, dest: Path, rel: str) -> dict[str, list[Video]]:
    out: dict[str, list[Video]] = {}
    for v in copy_videos(run_dir, dest, rel):
        out.setdefault(v.split or "other", []).append(v)
    order = {"test": 0, "val": 1, "train": 2}
    return dict(sorted(out.items(), key=lambda kv: order.get(kv[0], 3)))


def build_run_page(run_dir: Path, rows: pd.DataFrame, video_dest: Path, video_rel: str) -> RunPage:
    """Everything one run page shows, read from ``run_dir`` and its rows of the tidy frame."""
    meta = read_json(run_dir / "run.json", {}) or {}
    gens = timeline(run_dir, meta, rows)
    selected = meta.get("selected_generation")
    selected = int(selected) if isinstance(selected, int) else None
    parent = next((g.parent for g in gens if g.number == selected), None)
    cases, test_gen = test_grid(run_dir, rows)
    first = rows.iloc[0]
    title = f"{first['task']} · {first['model_label']} · obs={first['obs']} ref={first['ref']} r{first['replicate']}"
    return RunPage(title=title, run_dir=str(run_dir), identity=_identity(rows, meta), generations=gens,
                   selected=selected, parent=parent, files=selected_code(run_dir, selected, parent),
                   changelog=policy_changelog(run_dir, selected), total_usage=_total(gens, rows),
                   test_generation=test_gen, cases=cases, videos=_videos(run_dir, video_dest, video_rel),
                   revisions=revisions(run_dir, {g.number: g.parent for g in gens}))


def write_run_page(run_dir: Path, rows: pd.DataFrame, runs_dir: Path, stem: str) -> Path:
    """``runs_dir/STEM.html`` (and its videos under ``runs_dir/STEM_videos/``)."""
    page = build_run_page(run_dir, rows, runs_dir / f"{stem}_videos", f"{stem}_videos")
    return render("run.html", runs_dir / f"{stem}.html", page=page)
