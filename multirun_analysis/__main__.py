"""``python -m multirun_analysis DIR [DIR...] [--out OUTDIR] [--archive ARCHIVEDIR ...]``"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .load import NoRunsError
from .report import analyze, default_out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m multirun_analysis",
        description="Read clo run directories (run.json + results.parquet) found below the "
                    "given sweep/run directories and write the sweep's own table (Test success by "
                    "every key that varied), Tables I-III, Fig. 3, the success-against-cost figure and "
                    "if/elif branch counts as Markdown, LaTeX, CSV, PNG and PDF.",
    )
    p.add_argument("dirs", nargs="+", metavar="DIR", help="sweep or run directory")
    p.add_argument("--out", metavar="OUTDIR",
                   help="output directory (default: analysis/ inside the first DIR)")
    p.add_argument("--archive", action="extend", nargs="+", default=[], metavar="ARCHIVEDIR",
                   help="archive directory (manifest.json + <Task>/policy/) to count if/elif "
                        "statements in; may be repeated")
    p.add_argument("--no-reported", action="store_true",
                   help="do not add the paper's reported rows to Table I")
    p.add_argument("--html", action="store_true",
                   help="also write OUTDIR/report.html (self-contained: tables linked to one page per run, "
                        "figures, videos) with its assets in OUTDIR/report_files/")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = args.out or default_out(args.dirs)
    try:
        written = analyze(args.dirs, out, archives=args.archive,
                          reported=not args.no_reported, log=print, html=args.html)
    except NoRunsError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {len(written)} files to {out}:")
    for path in written.values():
        print(f"  {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
