"""method=evaluate: score any policy package on a split and write an ordinary run directory."""
from __future__ import annotations

from pathlib import Path

from clo.method import feedback
from clo.method.setup import RunContext


def run_evaluate(ctx: RunContext) -> dict:
    cfg = ctx.cfg
    split = cfg.split_name
    policy = Path(cfg.policy).resolve()
    results = ctx.evaluate(policy, split, f"evaluate {split}", ctx.run_dir / split / "videos")
    feedback.write_episodes(ctx.run_dir / split / "episodes.json", results)
    ctx.recorder.add(1, split, results, None, attempt=1, executable=any(r.executed for r in results))
    ctx.recorder.flush(selected=1, first_executable=1)
    return {"outcome": "evaluated", "policy": str(policy), "split": split, "successes": sum(r.success for r in results),
            "episodes": len(results), "selected_generation": 1, "first_executable_generation": 1}
