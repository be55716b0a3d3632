"""Look at a task's kitchens: render one case, a contact sheet of cases, or count their variety.

    python -m clo.sim TASK [--split train] [--index 0] [--out DIR] [--size 256]
        one case: PNGs of the three policy cameras and a front view in DIR
    python -m clo.sim TASK --grid N [--split train] [--start 0] [--out FILE.png] [--size 192]
        a contact sheet: one row per case (its variation, the front view, the policy cameras)
    python -m clo.sim stats TASK|all --cases N [--split train] [--start 0]
        one JSON object: per task, {dimension: {value: count}} over the cases (no simulator)
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from PIL import Image

from clo.sim.cases import SPLITS, make_case
from clo.sim.contact_sheet import VIEWS, contact_sheet, render_views
from clo.sim.registry import get_task, make_env
from clo.sim.variation_stats import resolve_tasks, stats

SCENE_DIR = Path("outputs/scenes")
SCENE_SIZE = 256
SHEET_SIZE = 192


def render_scene(task: str, split: str, index: int, out: Path, size: int) -> list[Path]:
    """Write one case's views (the policy cameras and the front view) as PNGs in ``out``."""
    case = make_case(task, split, index)
    env = make_env(task, case)
    env.reset_to_case(case)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, image in render_views(env, size, VIEWS).items():
        path = out / f"{task}_{split}{index}_{name}.png"
        Image.fromarray(image).save(path)
        paths.append(path)
    env.close()
    return paths


def write_sheet(task: str, split: str, start: int, n: int, out: Path | None, size: int) -> Path:
    out = out or SCENE_DIR / f"{task}_{split}{start}-{start + n - 1}_sheet.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    contact_sheet(task, split, start, n, size).save(out)
    return out


def _render_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m clo.sim", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("task")
    ap.add_argument("--split", default="train", choices=SPLITS)
    ap.add_argument("--index", type=int, default=0, help="the case to render (without --grid)")
    ap.add_argument("--grid", type=int, metavar="N", help="a contact sheet of N cases from --start")
    ap.add_argument("--start", type=int, default=0, help="the first case of the sheet")
    ap.add_argument("--out", type=Path, help=f"a directory (one case; default {SCENE_DIR}) or a PNG (--grid)")
    ap.add_argument("--size", type=int, help=f"tile size in pixels ({SCENE_SIZE}; --grid: {SHEET_SIZE})")
    return ap


def _stats_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m clo.sim stats",
                                 description="Count every variation dimension over a task's cases (JSON).")
    ap.add_argument("task", help="a task name, or all")
    ap.add_argument("--cases", type=int, default=200)
    ap.add_argument("--split", default="train", choices=SPLITS)
    ap.add_argument("--start", type=int, default=0)
    return ap


def main_stats(argv: list[str]) -> int:
    args = _stats_parser().parse_args(argv)
    try:
        report = stats(resolve_tasks(args.task), args.cases, args.split, args.start)
    except KeyError as err:
        print(err.args[0], file=sys.stderr)
        return 2
    print(json.dumps(report, indent=1))
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["stats"]:
        return main_stats(argv[1:])
    parser = _render_parser()
    args = parser.parse_args(argv)
    if args.grid is not None and args.grid < 1:
        parser.error(f"--grid {args.grid}: a contact sheet needs at least one case")
    try:
        get_task(args.task)
    except KeyError as err:
        print(err.args[0], file=sys.stderr)
        return 2
    if args.grid is not None:
        print(write_sheet(args.task, args.split, args.start, args.grid, args.out, args.size or SHEET_SIZE))
        return 0
    for p in render_scene(args.task, args.split, args.index, args.out or SCENE_DIR, args.size or SCENE_SIZE):
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
