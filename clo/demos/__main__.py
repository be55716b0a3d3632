"""Record scripted-expert demonstrations to HDF5 (RoboCasa legacy layout), resumably.

    python -m clo.demos TASK OUT.hdf5 [--split train] [--n 10] [--start 0] [--family dev] [--replicate 0] [--check-replay]

Case ids are (split, start..start+n-1); demos already in OUT.hdf5 for the same cases are kept.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import h5py
from rich.progress import Progress

from clo.demos.hdf5 import record_demos, replay_demo
from clo.sim.cases import FAMILY_BASES, family_seed_base, make_cases
from clo.sim.registry import get_task, make_env


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m clo.demos", description=__doc__.split("\n")[0])
    ap.add_argument("task", help="RoboCasa task name, e.g. OpenDrawer")
    ap.add_argument("out", type=Path)
    ap.add_argument("--split", default="train", choices=["train", "val", "test"])
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--family", default="dev", choices=sorted(FAMILY_BASES),
                    help="case family (dev: development; report: the experiment= presets)")
    ap.add_argument("--replicate", type=int, default=0)
    ap.add_argument("--height", type=int, default=128)
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--check-replay", action="store_true", help="replay every demo and report its outcome")
    args = ap.parse_args(argv)
    try:
        get_task(args.task)
    except KeyError as err:
        print(err.args[0], file=sys.stderr)
        return 2
    cases = make_cases(args.task, args.split, args.n, seed_base=family_seed_base(args.family, args.replicate), start=args.start)
    env = make_env(args.task, cases[0])
    with Progress() as bar:
        tid = bar.add_task(f"{args.task} demos", total=len(cases))
        records = record_demos(env, cases, args.out, builder_kw={"height": args.height, "width": args.width},
                               progress=lambda: bar.advance(tid))
    print(f"{len(records)} demos in {args.out} (mean {sum(r.steps for r in records) / len(records):.0f} steps)")
    if args.check_replay:
        with h5py.File(args.out, "r") as f:
            ok = [replay_demo(env, f["data"][f"demo_{i}"]) for i in range(len(records))]
        print(f"replay reproduces success in {sum(ok)}/{len(ok)} demos")
        return 0 if all(ok) else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
