"""The Jinja2 environment (templates under ``multirun_analysis/templates/``) and page writing."""

from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path
from typing import Any

import jinja2

TEMPLATES = Path(__file__).resolve().parent.parent / "templates"
ASSETS = "report_files"       # beside report.html: figures/, runs/
RUNS = "runs"


@lru_cache(maxsize=1)
def environment() -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)),
                             autoescape=jinja2.select_autoescape(["html"]), undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True)
    env.filters["pct"] = lambda sn: f"{100.0 * sn[0] / sn[1]:.0f}" if sn[1] else ""
    return env


def render(template: str, path: Path, **context: Any) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(environment().get_template(template).render(**context), encoding="utf-8")
    return path


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._") or "run"


def run_slugs(run_dirs: list[str], run_ids: list[str]) -> dict[str, str]:
    """run_dir -> a unique file stem for its page (the run id, numbered where two runs share one)."""
    out: dict[str, str] = {}
    used: set[str] = set()
    for run_dir, run_id in zip(run_dirs, run_ids):
        base = slug(run_id or Path(run_dir).name)
        name, i = base, 2
        while name in used:
            name, i = f"{base}-{i}", i + 1
        used.add(name)
        out[run_dir] = name
    return out
