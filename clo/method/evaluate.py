"""method=evaluate: score any policy package on a split, or on some of its cases (``case_ids=``), and
write an ordinary run directory."""
from __future__ import annotations

from pathlib import Path

from clo.method import feedback
from clo.method.setup import RunContext
from clo.runtime.video import package_digest


def run_evaluate(ctx: RunContext) -> dict:
    cfg = ctx.cfg
    split = cfg.split_name
    policy = Path(cfg.policy).resolve()
    videos = ctx.run_dir / split / "videos"
    if cfg.case_ids is None:
        results = ctx.evaluate(policy, split, f"evaluate {split}", videos)
    else:  # the ids were checked against the split at start (EvaluateMethodConfig.check)
        results = evaluate_cases(ctx, policy, split, [int(i) for i in dict.fromkeys(cfg.case_ids)], videos)
    feedback.write_episodes(ctx.run_dir / split / "episodes.json", results)
    ctx.recorder.add(1, split, results, None, attempt=1, executable=any(r.executed for r in results))
    ctx.recorder.flush(selected=1, first_executable=1)
    return {"outcome": "evaluated", "policy": str(policy), "split": split, "successes": sum(r.success for r in results),
            "episodes": len(results), "selected_generation": 1, "first_executable_generation": 1}


def evaluate_cases(ctx: RunContext, policy: Path, split: str, ids: list[int], videos: Path) -> list:
    """The episodes of the split's cases ``ids`` (to debug one case); with ``runtime.video`` each
    episode writes its video as it runs (``videos/<package digest>/{split}_{case_id}.mp4``)."""
    by_id = {c.case_id: c for c in ctx.cases[split]}
    ctx.cases[split] = [by_id[i] for i in ids]
    ctx.recorder.write_run_json(case_ids=ids)
    if not ctx.cfg.runtime.video:
        return ctx.evaluate(policy, split, f"evaluate {split} cases {ids}")
    return ctx.evaluator.record_videos(policy, ctx.interface, ctx.cases[split], videos / package_digest(policy),
                                       f"evaluate {split} cases {ids} (videos)")
