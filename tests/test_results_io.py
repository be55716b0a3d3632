"""results.parquet round-trips, and a short process that reads one exits cleanly every time."""
from __future__ import annotations

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import pandas as pd

from clo.job.records import read_results, write_results

READER = "import sys; from clo.job.records import read_results; df = read_results(sys.argv[1]); print(len(df))"


def _frame(n: int = 200) -> pd.DataFrame:
    return pd.DataFrame({"run_id": [f"r{i % 7}" for i in range(n)], "case_id": range(n),
                         "success": [i % 3 == 0 for i in range(n)], "sim_s": [0.5 * i for i in range(n)],
                         "error": [None if i % 2 else "Traceback ..." for i in range(n)]})


def test_results_round_trip(tmp_path):
    df = _frame()
    write_results(df, tmp_path / "results.parquet")
    pd.testing.assert_frame_equal(read_results(tmp_path / "results.parquet"), df)
    assert not (tmp_path / "results.parquet.tmp").exists()


def test_a_reader_process_never_aborts_at_exit(tmp_path):
    """pd.read_parquet made 5-20% of such processes abort with SIGABRT at exit (exit 134): pyarrow's
    IO threads, reading through a Python file object, outlived the read (apache/arrow#34314)."""
    path = tmp_path / "results.parquet"
    write_results(_frame(), path)

    def read_once(_):
        r = subprocess.run([sys.executable, "-c", READER, str(path)], capture_output=True, text=True, timeout=120)
        return r.returncode, r.stdout.strip(), r.stderr[-300:]

    with ThreadPoolExecutor(2) as pool:
        outcomes = list(pool.map(read_once, range(50)))
    bad = [o for o in outcomes if o[:2] != (0, "200")]
    assert not bad, f"{len(bad)} of 50 reader processes failed: {bad[:3]}"
