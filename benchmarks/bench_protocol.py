"""Whole-protocol wall time: Table I's source protocol (the four source tasks, split=source
10/10/30 cases, budget=source 5 generations, obs=full, ref=none) with model=synth and
runtime.workers=2, run through clo's own entry point (``clo -m``, one sweep, jobs one after the
other) on the dev case family, every output under a temporary directory. Runs it with robosuite's
stock step path (``CLO_STOCK_STEP=1``, read by ``clo.sim.kitchen_env``) and with clo's fast path,
one after the other in this one run, and prints both wall times and their ratio.

    python benchmarks/bench_protocol.py [--paths stock fast] [--tasks open_drawer ...]
                                        [--split source] [--budget source] [--keep DIR]

``--split quick --budget quick --tasks open_drawer`` is a quick check that the script works.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SOURCE_TASKS = ["turn_off_sink_faucet", "open_drawer", "pick_place_counter_to_sink", "turn_on_microwave"]


def command(out: Path, tasks: list[str], split: str, budget: str, generations: int | None) -> list[str]:
    """The sweep: one job per task, all outputs (runs, archives) under ``out``."""
    cmd = [
        sys.executable,
        "-m",
        "clo.cli",
        "-m",
        f"task={','.join(tasks)}",
        f"split={split}",
        "split.family=dev",
        f"budget={budget}",
        "obs=full",
        "ref=none",
        "model=synth",
        "runtime.workers=2",
        "runtime.progress=false",
        f"archive_root={out / 'archives'}",
        f"hydra.sweep.dir={out / 'multirun'}",
    ]
    if generations is not None:
        cmd.append(f"budget.generations={generations}")
    return cmd


def run(path: str, out: Path, args) -> tuple[float, int]:
    """One sweep on one step path: (wall seconds, exit status)."""
    env = dict(os.environ, CLO_STOCK_STEP="1" if path == "stock" else "0")
    cmd = command(out, args.tasks, args.split, args.budget, args.generations)
    print(f"[{path}] " + " ".join(cmd), flush=True)
    t = time.perf_counter()
    rc = subprocess.run(cmd, env=env).returncode
    wall = time.perf_counter() - t
    print(f"bench_protocol: {path} step path: wall {wall:.0f} s ({wall / 60:.1f} min), exit {rc}", flush=True)
    return wall, rc


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--paths", nargs="+", choices=["stock", "fast"], default=["stock", "fast"],
                    help="step paths to time, in this order")
    ap.add_argument("--tasks", nargs="*", default=SOURCE_TASKS)
    ap.add_argument("--split", default="source")
    ap.add_argument("--budget", default="source")
    ap.add_argument("--generations", type=int, default=None, help="override budget.generations")
    ap.add_argument("--keep", default=None, help="write outputs here (kept) instead of a temporary dir")
    args = ap.parse_args()
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="clo_bench_protocol_"))
    walls, failed = {}, 0
    for path in args.paths:
        walls[path], rc = run(path, root / path, args)
        failed = failed or rc
    print(f"tasks={','.join(args.tasks)} split={args.split} budget={args.budget} model=synth workers=2")
    for path, wall in walls.items():
        print(f"  {path:5s} {wall:7.0f} s  {wall / 60:5.1f} min")
    if len(walls) == 2:
        print(f"  stock/fast {walls['stock'] / walls['fast']:.2f}x")
    if not args.keep:
        shutil.rmtree(root, ignore_errors=True)
    sys.exit(failed)


if __name__ == "__main__":
    main()
