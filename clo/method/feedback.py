"""What the agent learns from an evaluation: Train in full, Validation as an aggregate only."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from clo.protocols import Workspace
from clo.runtime.episode import EpisodeResult

FRAMES = "frames"  # feedback/gNN/frames/: Train key frames (clo.runtime.keyframes)


def write_train(ws: Workspace, generation: int, results: list[EpisodeResult]) -> None:
    """``train_episodes.json``, ``train_traces.npz`` and, where the episodes carry key frames,
    ``frames/case_<id>_<kind>_s<step>.png`` (indexed per episode under ``frames``)."""
    out = ws.feedback(generation)
    out.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(out / FRAMES, ignore_errors=True)  # a repaired candidate's Train run replaces them
    episodes = []
    arrays = {}
    for r in results:
        s = dict(r.summary(), traceback=r.traceback, **phase_summary(r))
        if r.frames:
            s["frames"] = write_frames(out, r)
        episodes.append(s)
        key = f"case_{r.case.case_id}"
        for name, value in r.trace.items():
            arrays[f"{key}_{name}"] = np.asarray(value, dtype=str if name == "phase" else None)
    (out / "train_episodes.json").write_text(json.dumps(episodes, indent=1))
    np.savez_compressed(out / "train_traces.npz", **arrays)


def write_frames(out: Path, r: EpisodeResult) -> list[dict]:
    """The episode's key frames as PNGs under ``out/frames``; their index entries."""
    (out / FRAMES).mkdir(exist_ok=True)
    index = []
    for f in r.frames:
        rel = f"{FRAMES}/{f.file_name(r.case.case_id)}"
        (out / rel).write_bytes(f.png)
        index.append({"file": rel, "step": f.step, "kind": f.kind, "camera": f.camera})
    return index


def write_val(ws: Workspace, generation: int, results: list[EpisodeResult]) -> dict:
    """Only the aggregate reaches the agent: success count and the number of episodes."""
    out = ws.feedback(generation)
    out.mkdir(parents=True, exist_ok=True)
    summary = {"generation": generation, "successes": int(sum(r.success for r in results)),
               "episodes": len(results)}
    (out / "val_summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def phase_summary(r: EpisodeResult) -> dict:
    """The last phase the policy reported and its phases in order (repeats collapsed)."""
    phases = r.trace.get("phase", [])
    return {"last_phase": phases[-1] if phases else "",
            "phase_sequence": [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]}


def write_episodes(path: Path, results: list[EpisodeResult]) -> None:
    """Full per-episode records for the run directory (outside the workspace)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([dict(r.summary(), traceback=r.traceback, render_passes=dict(r.render_passes),
                                     video=str(r.video) if r.video else None, latches=r.latches, **phase_summary(r))
                                for r in results], indent=1))
