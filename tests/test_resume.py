"""An interrupted run resumes from its last completed generation without redoing finished work."""
import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd

ARGS = ["split.train=1", "split.val=1", "split.test=1", "budget.generations=3", "runtime.progress=false"]


def clo(run_dir, *extra):
    return [sys.executable, "-m", "clo", f"hydra.run.dir={run_dir}", *ARGS, *extra]


def test_sigkill_then_resume(tmp_path):
    run = tmp_path / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(clo(run, f"archive_root={tmp_path / 'arch'}"), cwd=tmp_path, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    marker = run / "generations" / "g01" / "candidate.json"
    deadline = time.time() + 300
    while not marker.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert marker.exists(), "generation 1 never completed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert json.loads((run / "run.json").read_text())["status"] == "running"
    g1_before = marker.read_text()
    transcript_before = (run / "generations" / "g01" / "transcript.jsonl").read_text()

    done = subprocess.run(clo(run, f"archive_root={tmp_path / 'arch'}"), cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    info = json.loads((run / "run.json").read_text())
    assert info["status"] == "done" and info["resumed_from"]["status"] == "running"
    assert marker.read_text() == g1_before
    assert (run / "generations" / "g01" / "transcript.jsonl").read_text() == transcript_before
    df = pd.read_parquet(run / "results.parquet")
    counts = df.groupby(["generation", "split"]).size()
    assert counts.to_dict() == {(g, s): 1 for g in (1, 2, 3) for s in ("train", "val", "test")}
    assert df.case_id.groupby([df.generation, df.split]).nunique().eq(1).all()

    # A finished run is skipped; a different config in the same directory is refused.
    again = subprocess.run(clo(run, f"archive_root={tmp_path / 'arch'}"), cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "already done" in again.stdout + again.stderr
    other = subprocess.run(clo(run, f"archive_root={tmp_path / 'arch'}", "split.seed_base=7"), cwd=tmp_path,
                           env=env, capture_output=True, text=True, timeout=300)
    assert other.returncode != 0 and "different config" in other.stdout + other.stderr
