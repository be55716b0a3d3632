"""Whole-protocol wall time: Table I's source protocol (the four source tasks, split=source
10/10/30 cases, budget=source 5 generations, obs=full, ref=none) with model=synth and
runtime.workers=2, run through clo's own entry point (``clo -m``) on the dev case family, with
robosuite's stock step path (``CLO_STOCK_STEP=1``, read by ``clo.sim.kitchen_env``) and with clo's
fast path. Prints each task's wall time on both paths, the protocol's totals and their ratio.

Each task is timed on the stock path and then at once on the fast path, so the two numbers of a
pair come from the same minutes of the machine. The stock protocol is long (17 min on a 2-core
machine at 07add26; hours with the old every-generation Test on a slower one), so the walls are
kept in ``DIR/walls.json`` (``--keep DIR``, default ``benchmarks/.protocol``): rerun the same
command after an interruption and the runs already timed are not rerun (a run cut off midway is
timed again from its start, in a fresh folder). ``--fresh`` forgets them. Each wall keeps the run's
outcome (selected generation, Test successes); the report prints both paths' outcomes and flags
DIFFER where they disagree, which a change of dynamics would cause.
``benchmarks/results/protocol_2core/walls.json`` is a committed run on a 2-core machine (its
commit and time are in each entry); ``--keep benchmarks/results/protocol_2core --report`` prints it.

    python benchmarks/bench_protocol.py [--paths stock fast] [--tasks open_drawer ...]
                                        [--split source] [--budget source] [--keep DIR] [--fresh]
                                        [--test-every-generation] [--report]

Test evaluates the first executable and the selected generation, as clo's method does by default;
``--test-every-generation`` also tests every other generation (clo's default before e7723d2, so a
walls.json without that setting holds walls timed that way).

``--split quick --budget quick --tasks open_drawer --keep /tmp/q`` is a quick check that it works;
``--report`` prints what ``DIR`` holds (missing runs as ``-``) and runs nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

SOURCE_TASKS = ["turn_off_sink_faucet", "open_drawer", "pick_place_counter_to_sink", "turn_on_microwave"]


def command(out: Path, task: str, args) -> list[str]:
    """One task's run, all outputs (run, archives) under ``out``."""
    cmd = [
        sys.executable, "-m", "clo.cli", "-m", f"task={task}", f"split={args.split}", "split.family=dev",
        f"budget={args.budget}", "obs=full", "ref=none", "model=synth", "runtime.workers=2",
        "runtime.progress=false", f"archive_root={out / 'archives'}", f"hydra.sweep.dir={out / 'multirun'}",
        f"method.evaluate_all_generations_on_test={str(args.test_every_generation).lower()}",
    ]
    if args.generations is not None:
        cmd.append(f"budget.generations={args.generations}")
    return cmd


def time_run(path: str, task: str, out: Path, args) -> dict:
    """One task on one step path, in a fresh ``out``: its wall seconds and exit status."""
    shutil.rmtree(out, ignore_errors=True)
    env = dict(os.environ, CLO_STOCK_STEP="1" if path == "stock" else "0")
    cmd = command(out, task, args)
    print(f"[{path}] " + " ".join(cmd), flush=True)
    t = time.perf_counter()
    rc = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL).returncode
    wall = time.perf_counter() - t
    outcome = run_outcome(out)
    print(f"bench_protocol: {task} {path}: wall {wall:.0f} s ({wall / 60:.1f} min), exit {rc}, {outcome}", flush=True)
    shutil.rmtree(out, ignore_errors=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=Path(__file__).parent).stdout.strip()
    return {"wall_s": wall, "exit": rc, "finished": time.strftime("%Y-%m-%d %H:%M:%S"), "commit": commit or None,
            "outcome": outcome}


def run_outcome(out: Path) -> dict | None:
    """What the timed run did (its run.json): a wall means little without the generations it ran
    and the episodes it scored, and the two step paths must agree on them (same dynamics)."""
    found = sorted(out.glob("multirun/*/run.json"))
    if len(found) != 1:
        return None
    run = json.loads(found[0].read_text())
    return {k: run.get(k) for k in ("outcome", "generations", "selected_generation",
                                    "first_executable_generation", "test_successes", "test_episodes")}


def outcomes(walls: dict, task: str, paths: list[str]) -> str:
    """Each path's Test successes and selected generation; DIFFER where two paths disagree."""
    got = {p: walls[f"{task}/{p}"].get("outcome") for p in paths if f"{task}/{p}" in walls}
    cells = [f"{p}: test {o['test_successes']}/{o['test_episodes']}, selected g{o['selected_generation']}"
             if o else f"{p}: outcome not kept" for p, o in got.items()]
    kept = [o for o in got.values() if o]
    return "; ".join(cells) + ("  DIFFER" if any(o != kept[0] for o in kept) else "")


def report(walls: dict, tasks: list[str], paths: list[str]) -> None:
    """Per-task walls, the protocol's totals, and the stock/fast ratio over the tasks timed on both
    paths (an incomplete benchmark's totals cover different tasks, so they are not divided)."""
    print(f"{'task':28s}" + "".join(f" {p + ' s':>9s}" for p in paths) + ("  stock/fast" if len(paths) == 2 else ""))
    totals, paired = dict.fromkeys(paths, 0.0), dict.fromkeys(paths, 0.0)
    for task in tasks:
        row = [walls.get(f"{task}/{p}", {}).get("wall_s") for p in paths]
        for p, w in zip(paths, row):
            totals[p] += w or 0.0
            paired[p] += w if None not in row else 0.0
        cells = "".join(f" {w:9.0f}" if w is not None else f" {'-':>9s}" for w in row)
        ratio = f"  {row[0] / row[1]:10.2f}" if len(row) == 2 and None not in row else f"  {'':10s}"
        print(f"{task:28s}{cells}{ratio}  {outcomes(walls, task, paths)}")
    complete = all(f"{t}/{p}" in walls for t in tasks for p in paths)
    print(f"{'protocol' if complete else 'timed so far (incomplete)':28s}" + "".join(f" {totals[p]:9.0f}" for p in paths))
    if len(paths) == 2 and paired[paths[1]]:
        print(f"{'tasks timed on both paths':28s}" + "".join(f" {paired[p]:9.0f}" for p in paths)
              + f"  {paired[paths[0]] / paired[paths[1]]:10.2f}")
    print("minutes: " + ", ".join(f"{p} {totals[p] / 60:.1f}" for p in paths))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--paths", nargs="+", choices=["stock", "fast"], default=["stock", "fast"],
                    help="step paths to time, in this order, for each task")
    ap.add_argument("--tasks", nargs="*", default=SOURCE_TASKS)
    ap.add_argument("--split", default="source")
    ap.add_argument("--budget", default="source")
    ap.add_argument("--generations", type=int, default=None, help="override budget.generations")
    ap.add_argument("--test-every-generation", action="store_true",
                    help="Test every executable generation, not only the first executable and the selected one")
    ap.add_argument("--keep", default=str(Path(__file__).parent / ".protocol"),
                    help="folder for walls.json and the runs in progress")
    ap.add_argument("--fresh", action="store_true", help="forget the walls timed before")
    ap.add_argument("--report", action="store_true", help="print the walls kept in DIR; run nothing")
    args = ap.parse_args()
    root = Path(args.keep)
    root.mkdir(parents=True, exist_ok=True)
    record = root / "walls.json"
    settings = {"split": args.split, "budget": args.budget, "generations": args.generations,
                "test_every_generation": args.test_every_generation}
    saved = json.loads(record.read_text()) if record.exists() and not args.fresh else {}
    if "settings" in saved:
        saved["settings"].setdefault("test_every_generation", True)  # timed before the setting existed
    if saved.get("settings", settings) != settings:
        sys.exit(f"{record} holds walls for {saved['settings']}, not {settings}: pass --fresh or another --keep")
    walls = saved.get("walls", {})
    for task in [] if args.report else args.tasks:
        for path in args.paths:
            if f"{task}/{path}" not in walls:
                walls[f"{task}/{path}"] = time_run(path, task, root / "run", args)
                record.write_text(json.dumps({"settings": settings, "walls": walls}, indent=1))
    report(walls, args.tasks, args.paths)
    sys.exit(int(any(w["exit"] for w in walls.values())))


if __name__ == "__main__":
    main()
