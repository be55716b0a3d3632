"""What the agent learns from an evaluation: Train in full, Validation as an aggregate only."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from clo.protocols import Workspace
from clo.runtime.episode import EpisodeResult


def write_train(ws: Workspace, generation: int, results: list[EpisodeResult]) -> None:
    out = ws.feedback(generation)
    out.mkdir(parents=True, exist_ok=True)
    episodes = []
    arrays = {}
    for r in results:
        s = r.summary()
        s["traceback"] = r.traceback
        phases = r.trace.get("phase", [])
        s["last_phase"] = phases[-1] if phases else ""
        s["phase_sequence"] = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
        episodes.append(s)
        key = f"case_{r.case.case_id}"
        for name, value in r.trace.items():
            arrays[f"{key}_{name}"] = np.asarray(value, dtype=str if name == "phase" else None)
    (out / "train_episodes.json").write_text(json.dumps(episodes, indent=1))
    np.savez_compressed(out / "train_traces.npz", **arrays)


def write_val(ws: Workspace, generation: int, results: list[EpisodeResult]) -> dict:
    """Only the aggregate reaches the agent: success count and the number of episodes."""
    out = ws.feedback(generation)
    out.mkdir(parents=True, exist_ok=True)
    summary = {"generation": generation, "successes": int(sum(r.success for r in results)),
               "episodes": len(results)}
    (out / "val_summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def write_episodes(path: Path, results: list[EpisodeResult]) -> None:
    """Full per-episode records for the run directory (outside the workspace)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([dict(r.summary(), traceback=r.traceback, render_passes=dict(r.render_passes),
                                     video=str(r.video) if r.video else None, latches=r.latches)
                                for r in results], indent=1))
