"""What a tracker logs of a finished run, read from its run directory (run.json, results.parquet,
selected/, the videos): the same numbers the analysis counts, with no tracking library imported."""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from clo.job.records import read_results, read_run_json

#: run.json keys a tracker attaches to the run as tags (its identity)
IDENTITY = ("experiment", "task", "task_role", "obs", "ref", "model", "agent", "method", "replicate")
#: results.parquet's LLM usage columns and the names they are logged under (``llm/<name>``)
USAGE = {"llm_calls": "calls", "prompt_tokens": "prompt_tokens", "completion_tokens": "completion_tokens",
         "cost_usd": "cost_usd"}
#: run.json keys logged as the run's summary
SUMMARY = ("status", "outcome", "generations", "selected_generation", "first_executable_generation", "wall_s")


@dataclass
class TrackedRun:
    """A run directory as a tracker logs it. ``generations``: (generation, metrics) in order, each
    with ``train/success`` and ``val/success`` (rates, where the split ran) and the generation's
    agent-session usage ``llm/*``; ``summary``: Test success of the selected (and first executable)
    generation, usage totals and run.json's outcome. ``selected_policy``: the frozen package's folder;
    ``videos``: the run's rollout MP4s (``runtime.video=true``)."""

    run_dir: Path
    name: str
    key: str
    tags: dict[str, str]
    generations: list[tuple[int, dict[str, float]]] = field(default_factory=list)
    summary: dict[str, object] = field(default_factory=dict)
    selected_policy: Path | None = None
    videos: list[Path] = field(default_factory=list)


def _rate(rows: pd.DataFrame) -> float:
    return float(rows["success"].astype(bool).mean())


def _generation_metrics(df: pd.DataFrame) -> list[tuple[int, dict[str, float]]]:
    """Train/Validation success per generation, and its usage (each Train/Validation row of a
    generation repeats that generation's session totals, so its first row holds them)."""
    out = []
    fitted = df[df["split"].isin(["train", "val"])]
    for g, rows in fitted.groupby("generation", sort=True):
        metrics = {f"{split}/success": _rate(part) for split, part in rows.groupby("split")}
        metrics.update({f"llm/{name}": float(rows[c].iloc[0]) for c, name in USAGE.items() if c in rows})
        out.append((int(g), metrics))
    return out


def _test_summary(df: pd.DataFrame) -> dict[str, float]:
    test = df[df["split"] == "test"]
    out: dict[str, float] = {}
    for flag, prefix in (("selected", "test"), ("first_executable", "test_first_executable")):
        rows = test[test[flag].fillna(False).astype(bool)] if flag in test else test.iloc[0:0]
        if flag == "selected" and rows.empty:
            rows = test  # method=bc, method=evaluate, no executable policy: the Test rows are the run's
        if not rows.empty:
            out.update({f"{prefix}/success": _rate(rows), f"{prefix}/successes": int(rows["success"].sum()),
                        f"{prefix}/episodes": len(rows)})
    return out


def _usage_totals(df: pd.DataFrame, generations: list[tuple[int, dict[str, float]]]) -> dict[str, float]:
    """Usage over the run: the sum over generations (iterative), else over the rows (online)."""
    if generations:
        return {f"llm/{name}_total": sum(m.get(f"llm/{name}", 0.0) for _, m in generations) for name in USAGE.values()}
    return {f"llm/{name}_total": float(df[c].sum()) for c, name in USAGE.items() if c in df}


def read_run(run_dir: Path) -> TrackedRun | None:
    """The run in ``run_dir`` as a tracker logs it; None when it has no run.json (the job stopped
    before its run started). ``key`` changes whenever run.json does, so a finished run logged
    again (a sweep rerun skips finished runs) is recognised."""
    run_dir = Path(run_dir)
    meta = read_run_json(run_dir)
    if meta is None:
        return None
    results = run_dir / "results.parquet"
    df = read_results(results) if results.exists() else pd.DataFrame(columns=["generation", "split", "success"])
    generations = _generation_metrics(df)
    summary = {k: meta[k] for k in SUMMARY if meta.get(k) is not None}
    summary.update(_test_summary(df))
    summary.update(_usage_totals(df, generations))
    selected = run_dir / "selected" / "policy"
    return TrackedRun(
        run_dir=run_dir,
        name=str(meta.get("run_id") or run_dir.name),
        key=hashlib.sha256((run_dir / "run.json").read_bytes()).hexdigest()[:16],
        tags={k: str(meta[k]) for k in IDENTITY if meta.get(k) is not None},
        generations=generations,
        summary=summary,
        selected_policy=selected if selected.is_dir() else None,
        videos=sorted([*run_dir.glob("generations/*/videos/**/*.mp4"), *run_dir.glob("test/videos/**/*.mp4")]),
    )
