"""clo run directories -> tidy DataFrame -> the paper's Tables I-III, Fig. 3, branch counts.

    python -m multirun_analysis DIR [DIR...] [--out OUTDIR] [--archive ARCHIVEDIR ...]
                                [--no-reported]

Library use::

    from multirun_analysis import analyze, load_runs
    df, skipped = load_runs(["multirun/2026-12-12/10-00-00"])
    written = analyze(["multirun/2026-12-12/10-00-00"])   # {file name: Path}
"""

from .branches import BranchCount, branch_table, count_archive, count_implementation, count_source
from .load import NoRunsError, SkippedRun, discover, format_skipped, load_runs
from .report import analyze, default_out
from .selection import per_run_counts
from .tables import table1, table2
from .transfer import table3, transfer_replicates

__all__ = [
    "BranchCount", "NoRunsError", "SkippedRun", "analyze", "branch_table", "count_archive",
    "count_implementation", "count_source", "default_out", "discover", "format_skipped",
    "load_runs", "per_run_counts", "table1", "table2", "table3", "transfer_replicates",
]
