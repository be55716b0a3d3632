"""Dev loop for the offline synthesizer (dev family only): re-synthesize generation 1 from a run's
workspace with the current ``clo.agents.synth`` and score it on dev cases, per case with the
kitchen's yaw and layout, so a change to the synthesizer is measured without re-recording demos.

    python tools/synth_dev.py RUN_DIR [--split test] [--n 12] [--out DIR] [--workers 2]

RUN_DIR is any run directory whose workspace holds demos (e.g. ``clo task=open_drawer
split.train=8 split.val=0 split.test=0 budget.generations=1 export_archive=false``).
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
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


def evaluate(cfg, policy: Path, split: str, n: int, out: Path, workers: int) -> pd.DataFrame:
    run = out / f"eval_{split}"
    shutil.rmtree(run, ignore_errors=True)
    cmd = [sys.executable, "-m", "clo", "method=evaluate", f"policy={policy}", f"split_name={split}",
           f"task={get_task(cfg.task.name).option}", f"obs={cfg.obs.option}", f"split.{split}={n}",
           "split.family=dev", f"runtime.workers={workers}", "runtime.progress=false", f"hydra.run.dir={run}"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return pd.read_parquet(run / "results.parquet")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--split", default="test")
    ap.add_argument("--n", type=int, default=12)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    cfg = OmegaConf.load(a.run / ".hydra" / "config.yaml")
    out = a.out or a.run.parent / f"{a.run.name}_dev"
    out.mkdir(parents=True, exist_ok=True)
    policy = synthesize(a.run, out)
    rows = evaluate(cfg, policy, a.split, a.n, out, a.workers)
    env_cls = get_task(cfg.task.name).env_class()
    cases = {c.case_id: c for c in make_cases(cfg.task.name, a.split, a.n, family_seed_base("dev", 0))}
    for _, r in rows.sort_values("case_id").iterrows():
        lay = env_cls.layout_for(cases[int(r.case_id)])
        var = lay.meta.get("variation", {})
        print(f"{int(r.case_id)} {'OK ' if r.success else 'bad'} steps={int(r.steps):4d} "
              f"yaw={round(float(lay.task_frame.yaw) * 57.3) % 360:3d} {var.get('layout', '')} "
              f"{var.get('handle_type', '')} {str(r.error)[:60]}")
    print(f"{cfg.task.name}: {int(rows.success.sum())}/{len(rows)}")


if __name__ == "__main__":
    main()
