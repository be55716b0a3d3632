"""An interrupted run resumes from its last completed generation without redoing finished work."""
import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from clo.job.records import read_results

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
    df = read_results(run / "results.parquet")
    counts = df.groupby(["generation", "split"]).size()
    tested = {info["first_executable_generation"], info["selected_generation"]}
    assert counts.to_dict() == {**{(g, s): 1 for g in (1, 2, 3) for s in ("train", "val")},
                                **{(g, "test"): 1 for g in tested}}
    assert df.case_id.groupby([df.generation, df.split]).nunique().eq(1).all()

    # A finished run is skipped; a different config in the same directory is refused.
    again = subprocess.run(clo(run, f"archive_root={tmp_path / 'arch'}"), cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "already done" in again.stdout + again.stderr
    other = subprocess.run(clo(run, f"archive_root={tmp_path / 'arch'}", "replicate=7"), cwd=tmp_path,
                           env=env, capture_output=True, text=True, timeout=300)
    assert other.returncode != 0 and "different config" in other.stdout + other.stderr
    assert "replicate: 0 -> 7" in other.stdout + other.stderr  # names what changed (run's config.json)


def test_resume_refusal_names_the_settings_that_differ(compose, tmp_path):
    from clo.job.records import CONFIG_FILE, config_digest, digested_config
    from clo.job.runner import ResumeError, resume_point

    old, new = compose(["method.evaluate_all_generations_on_test=true", "split.test=7"]), compose([])
    (tmp_path / "run.json").write_text(json.dumps({"config_digest": config_digest(old), "status": "done"}))
    with pytest.raises(ResumeError, match="predates config.json"):
        resume_point(tmp_path, config_digest(new), True, digested_config(new))
    (tmp_path / CONFIG_FILE).write_text(json.dumps(digested_config(old)))
    with pytest.raises(ResumeError) as err:
        resume_point(tmp_path, config_digest(new), True, digested_config(new))
    changes = f"method.evaluate_all_generations_on_test: true -> false; split.test: 7 -> {new.split.test}"
    assert changes in str(err.value) and "pass its values back as overrides" in str(err.value)
    assert resume_point(tmp_path, config_digest(old), True, digested_config(old)) is not None  # same config: done


SWEEP = ["-m", "task=open_drawer", "obs=full,rgb_only", "split.train=1", "split.val=1", "split.test=2",
         "budget.generations=2", "export_archive=false", "runtime.progress=false"]
TABLE_FILES = ("table1_source.csv", "table2_ablation.csv", "table1_source.md", "table2_ablation.md")
ROW_KEY = ["generation", "split", "case_id"]
OUTCOME = ROW_KEY + ["success", "steps", "error", "selected", "first_executable"]


def sweep(sweep_dir, cwd, **kw):
    cmd = [sys.executable, "-m", "clo", *SWEEP, f"hydra.sweep.dir={sweep_dir}", f"archive_root={cwd / 'arch'}"]
    return subprocess.Popen(cmd, cwd=cwd, env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, **kw)


def job_dirs(sweep_dir):
    return sorted(p for p in sweep_dir.iterdir() if (p / "run.json").exists())


@pytest.mark.slow
def test_sigkill_in_the_middle_of_a_sweep_then_rerun_gives_the_same_tables(tmp_path):
    from multirun_analysis import analyze

    whole = sweep(tmp_path / "whole", tmp_path)
    assert whole.wait(timeout=900) == 0, whole.stderr.read()[-3000:]

    cut = tmp_path / "cut"
    proc = sweep(cut, tmp_path)
    deadline = time.time() + 900
    # kill while the second job is inside its second generation (its first one is complete)
    while time.time() < deadline and proc.poll() is None:
        if list(cut.glob("1_*/generations/g01/candidate.json")):
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the sweep ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    first, second = job_dirs(cut)
    assert json.loads((first / "run.json").read_text())["status"] == "done"
    assert json.loads((second / "run.json").read_text())["status"] == "running"
    first_started = json.loads((first / "run.json").read_text())["started_at"]

    again = sweep(cut, tmp_path)                     # the same command again
    assert again.wait(timeout=900) == 0, again.stderr.read()[-3000:]
    assert json.loads((first / "run.json").read_text())["started_at"] == first_started  # not redone
    assert json.loads((second / "run.json").read_text())["resumed_from"]["status"] == "running"

    for a, b in zip(job_dirs(tmp_path / "whole"), job_dirs(cut), strict=True):
        assert a.name == b.name
        ra, rb = (read_results(d / "results.parquet") for d in (a, b))
        assert not rb.duplicated(ROW_KEY).any() and len(rb) == len(ra)          # none duplicated or lost
        sort = lambda df: df[OUTCOME].sort_values(ROW_KEY).reset_index(drop=True)  # noqa: E731
        pd.testing.assert_frame_equal(sort(ra), sort(rb))
    out_a, out_b = analyze([tmp_path / "whole"], tmp_path / "ta"), analyze([cut], tmp_path / "tb")
    for name in TABLE_FILES:
        assert out_a[name].read_text() == out_b[name].read_text(), name


def test_agent_memory_is_restored_to_the_last_completed_generation(tmp_path):
    from clo.protocols import Workspace

    ws = Workspace(tmp_path / "ws")
    ws.init({"task": "T"}, "# interface\n")
    (ws.root / "notes").mkdir()
    (ws.root / "notes" / "attempts.json").write_text("[1]")
    ws.save_memory(tmp_path / "g01_memory")
    (ws.root / "notes" / "attempts.json").write_text("[1, 2]")   # an interrupted generation's note
    (ws.root / "scratch.txt").write_text("half-done")
    ws.restore_memory(tmp_path / "g01_memory")
    assert (ws.root / "notes" / "attempts.json").read_text() == "[1]"
    assert not (ws.root / "scratch.txt").exists()
    assert (ws.policy_dir / "policy.py").exists() and ws.interface() == {"task": "T"}  # managed: kept
    ws.restore_memory(None)
    assert not (ws.root / "notes").exists() and ws.interface_md.exists()
