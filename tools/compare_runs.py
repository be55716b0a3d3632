"""Do two trees of clo run directories hold the same results? (e.g. before and after a refactor)

``python tools/compare_runs.py BEFORE AFTER`` pairs the run directories of the two trees by their
path (archive-build directories, which carry a timestamp, by the task they built), then compares:

- every file of every policy package (``generations/gNN/policy``, ``selected/policy``, archives),
  byte for byte;
- ``results.parquet`` row by row, leaving out timings (``sim_s``, ``policy_s``) and with the tree's
  own path replaced in error texts;
- the analysis tables (``analysis/*.md|csv|tex``) with the same path rewriting (and timestamps in
  archive-build run ids left out).

Prints one line per difference and a summary; exits 1 if anything differs.
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

TIMINGS = ("sim_s", "policy_s")
STAMP = re.compile(r"\d{4}-\d{2}-\d{2}_\d{2}-\d{2}-\d{2}_")


def key(root: Path, path: Path) -> str:
    return STAMP.sub("", str(path.relative_to(root)))


def run_dirs(root: Path) -> dict[str, Path]:
    return {key(root, p.parent): p.parent for p in root.rglob("run.json")}


def package_files(root: Path) -> dict[str, Path]:
    return {key(root, p): p for p in root.rglob("*") if p.is_file() and "policy" in p.parts
            and "__pycache__" not in p.parts and "workspace" not in p.parts and p.suffix != ".pyc"}


def frame(path: Path, root: Path):
    from clo.job.records import read_results

    df = read_results(path).drop(columns=[c for c in TIMINGS if c], errors="ignore")
    for col in df.columns:
        if df[col].dtype == object or str(df[col].dtype).startswith("str"):
            df[col] = df[col].astype(str).str.replace(str(root), "<ROOT>", regex=False)
            df[col] = df[col].str.replace(STAMP, "", regex=True)
    return df.reset_index(drop=True)


def compare(a: Path, b: Path) -> list[str]:
    import pandas as pd

    diffs = []
    ra, rb = run_dirs(a), run_dirs(b)
    diffs += [f"run only in {a}: {k}" for k in sorted(ra.keys() - rb.keys())]
    diffs += [f"run only in {b}: {k}" for k in sorted(rb.keys() - ra.keys())]
    for k in sorted(ra.keys() & rb.keys()):
        pa, pb = ra[k] / "results.parquet", rb[k] / "results.parquet"
        if pa.exists() != pb.exists():
            diffs.append(f"{k}: results.parquet in one tree only")
        elif pa.exists():
            fa, fb = frame(pa, a), frame(pb, b)
            try:
                pd.testing.assert_frame_equal(fa, fb, check_dtype=False)
            except AssertionError as exc:
                diffs.append(f"{k}/results.parquet differs: {str(exc).splitlines()[0:3]}")
    fa, fb = package_files(a), package_files(b)
    diffs += [f"package file only in {a}: {k}" for k in sorted(fa.keys() - fb.keys())]
    diffs += [f"package file only in {b}: {k}" for k in sorted(fb.keys() - fa.keys())]
    diffs += [f"package file differs: {k}" for k in sorted(fa.keys() & fb.keys())
              if fa[k].read_bytes() != fb[k].read_bytes()]
    for ta in sorted(a.rglob("analysis/*")):
        if ta.suffix not in (".md", ".csv", ".tex"):
            continue
        tb = b / ta.relative_to(a)
        norm = lambda p, r: STAMP.sub("", p.read_text().replace(str(r), "<ROOT>")) if p.exists() else None  # noqa: E731
        if norm(ta, a) != norm(tb, b):
            diffs.append(f"analysis differs: {ta.relative_to(a)}")
    print(f"compared {len(ra.keys() & rb.keys())} runs, {len(fa.keys() & fb.keys())} package files")
    return diffs


def main() -> int:
    a, b = (Path(p).resolve() for p in sys.argv[1:3])
    diffs = compare(a, b)
    for d in diffs:
        print(d)
    print(f"{len(diffs)} difference(s)")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
