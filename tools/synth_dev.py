"""Dev loop for the offline synthesizer (dev family only): re-synthesize generation 1 from a run's
workspace with the current ``clo.agents.synth`` and score it on dev cases, per case with the
kitchen's yaw and layout, so a change to the synthesizer is measured without re-recording demos.

    python tools/synth_dev.py RUN_DIR [--split test] [--n 12] [--out DIR] [--workers 2] [--policy DIR]

Each failed episode gets a cause (perception, approach, grasp, articulation, placement, timeout)
from the synthesizer's own diagnosis of its trace.

RUN_DIR is any run directory whose workspace holds demos (e.g. ``clo task=open_drawer
split.train=8 split.val=0 split.test=0 budget.generations=1 export_archive=false``).
"""
from __future__ import annotations

import argparse
import json
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from clo.agents.synth.agent import SynthAgent
from clo.protocols import Workspace
from clo.sim.cases import family_seed_base, make_cases
from clo.sim.registry import get_task


def synthesize(run: Path, out: Path) -> Path:
    ws = Workspace(out / "workspace")
    shutil.rmtree(ws.root, ignore_errors=True)
    shutil.copytree(run / "workspace", ws.root, ignore=shutil.ignore_patterns("policy", "feedback", "notes"))
    ws.feedback_dir.mkdir()
    turn = SynthAgent(seed=0).initial(ws)
    (out / "transcript.json").write_text(json.dumps(turn.transcript, indent=1, default=str))
    return ws.policy_dir


def evaluate(run: Path, policy: Path, split: str, n: int, out: Path, workers: int):
    """Episodes of ``policy`` on the first ``n`` dev cases of ``split``, in this process's evaluator
    (the run's own task, horizon and observation settings)."""
    from hydra import compose, initialize_config_dir

    from clo.config import CONF_DIR, register_configs
    from clo.runtime.evaluator import Evaluator

    register_configs()
    overrides = [o for o in OmegaConf.load(run / ".hydra" / "overrides.yaml") if not o.startswith("hydra")]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[*overrides, f"runtime.workers={workers}",
                                                          "runtime.progress=false"])
    ev = Evaluator(cfg.task.name, cfg.task.horizon, cfg.obs, cfg.runtime, out / "scratch")
    cases = make_cases(cfg.task.name, split, n, family_seed_base("dev", 0))
    iface = json.loads((run / "workspace" / "interface.json").read_text())
    try:
        return cfg, ev.run(policy, iface, cases, f"dev {split}")
    finally:
        ev.close()


def cause(result, params: dict) -> str:
    """A failed episode's cause (perception, approach, grasp, articulation, placement, timeout,
    error), from the synthesizer's own diagnosis of its trace."""
    key = f"case_{result.case.case_id}"
    traces = {f"{key}_{k}": np.asarray(v, dtype=str if k == "phase" else None) for k, v in result.trace.items()}
    ep = {"case_id": result.case.case_id, "success": result.success, "error": result.error}
    diag = SynthAgent.diagnose(ep, traces, params)
    places = any(p["hold"] and p["gripper"] < 0 for p in params["phases"])
    final = params["phases"][-1]["name"]
    if diag in ("success", "error", "missed_grasp"):
        return {"missed_grasp": "grasp"}.get(diag, diag)
    if diag == "target_not_seen":
        return "perception"
    if diag == "final_still_moving":
        return "timeout"
    if diag in ("final_reached_not_done", f"stuck:{final}"):   # the last stroke did not do it
        return "placement" if places else "articulation"
    return "approach"   # out of reach, or stuck before the last phase


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--split", default="test")
    ap.add_argument("--n", type=int, default=12)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--policy", type=Path, default=None, help="score this package instead of re-synthesizing")
    a = ap.parse_args()
    out = a.out or a.run.parent / f"{a.run.name}_dev"
    out.mkdir(parents=True, exist_ok=True)
    policy = a.policy or synthesize(a.run, out)
    params = json.loads((policy / "params.json").read_text())
    cfg, results = evaluate(a.run, policy, a.split, a.n, out, a.workers)
    env_cls = get_task(cfg.task.name).env_class()
    causes = Counter()
    for r in results:
        var = env_cls.layout_for(r.case).meta.get("variation", {})
        why = "" if r.success else cause(r, params)
        causes[why or "success"] += 1
        print(f"{r.case.case_id} {'OK ' if r.success else 'bad'} steps={r.steps:4d} "
              f"yaw={round(float(env_cls.layout_for(r.case).task_frame.yaw) * 57.3) % 360:3d} "
              f"{var.get('layout_family', '')} {var.get('handle_type', '')} {why} {r.trace.get('phase', [''])[-1]}"
              f" {r.error[:60]}")
    print(f"{cfg.task.name}: {sum(r.success for r in results)}/{len(results)}  causes: {dict(causes)}")


if __name__ == "__main__":
    main()
