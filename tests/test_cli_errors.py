"""Errors of the user's making end `clo` with their message alone (no traceback) and exit status
2, in a single run and at the end of a sweep, and the job's log says the same; HYDRA_FULL_ERROR=1
shows the traceback; bugs keep theirs."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from clo.cli import exit_on_user_error
from clo.errors import USER_ERROR_STATUS, ConfigError, is_user_error
from clo.job.runner import failure

REPO = Path(__file__).resolve().parent.parent


def clo(tmp_path: Path, *args: str, **env: str) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if k not in ("HYDRA_FULL_ERROR", "OPENAI_API_KEY")}
    return subprocess.run([sys.executable, "-m", "clo", *args], cwd=tmp_path, capture_output=True, text=True,
                          env={**environ, "PYTHONPATH": str(REPO), **env}, timeout=300)


def assert_user_error(done: subprocess.CompletedProcess, message: str) -> None:
    assert done.returncode == USER_ERROR_STATUS, done.stderr[-3000:]
    assert message in done.stderr and "Traceback" not in done.stderr + done.stdout, done.stderr[-3000:]


def test_a_config_error_is_its_message_with_status_2_and_in_the_job_log(tmp_path):
    run_dir = tmp_path / "run"
    done = clo(tmp_path, "split.train=-1", f"hydra.run.dir={run_dir}")
    assert_user_error(done, "split.train must be >= 0")
    assert "split.train must be >= 0" in (run_dir / "clo.log").read_text()


def test_hydra_full_error_shows_the_traceback(tmp_path):
    done = clo(tmp_path, "split.train=-1", f"hydra.run.dir={tmp_path / 'run'}", HYDRA_FULL_ERROR="1")
    assert done.returncode != 0 and "Traceback" in done.stderr and "split.train must be >= 0" in done.stderr


def test_a_refused_resume(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "run.json").write_text(json.dumps({"status": "done", "config_digest": "another"}))
    assert_user_error(clo(tmp_path, f"hydra.run.dir={run_dir}"), "holds a run of a different config")


def test_a_missing_archive(tmp_path):
    done = clo(tmp_path, "ref=best4", "archive_autobuild=false", f"archive_dir={tmp_path / 'empty'}",
               f"hydra.run.dir={tmp_path / 'run'}")
    assert_user_error(done, "Build them first with: clo -m experiment=table1_source model=synth")


@pytest.mark.slow  # another process start; is_user_error's SessionStopped kinds are checked below
def test_a_missing_key(tmp_path):
    assert_user_error(clo(tmp_path, "model=openai", f"hydra.run.dir={tmp_path / 'run'}"), "export OPENAI_API_KEY=")


def test_a_sweep_ends_with_the_message_and_each_job_log_says_it(tmp_path):
    sweep = tmp_path / "sweep"
    done = clo(tmp_path, "-m", "split.train=-1,-2", f"hydra.sweep.dir={sweep}", "hydra.sweep.subdir=${hydra.job.num}")
    assert_user_error(done, "split.train must be >= 0")
    for job in ("0", "1"):
        assert "split.train must be >= 0" in (sweep / job / "clo.log").read_text()


def test_user_errors_exit_2_and_bugs_go_on_to_hydra(capsys):
    def config_error():
        raise ConfigError("split.train must be >= 0")

    with pytest.raises(SystemExit) as stop:
        exit_on_user_error(config_error)
    assert stop.value.code == USER_ERROR_STATUS
    assert capsys.readouterr().err == "clo: error: split.train must be >= 0\n"

    def bug():
        raise KeyError("a bug")

    with pytest.raises(KeyError):
        exit_on_user_error(bug)


def test_which_errors_are_the_users():
    from clo.archive import ArchiveMissing
    from clo.job.runner import ResumeError
    from clo.llm.errors import SessionStopped
    from clo.runtime.backends import SandboxUnavailable

    for exc in (ConfigError("x"), ArchiveMissing("x"), ResumeError("x"), SandboxUnavailable("x"),
                SessionStopped("export OPENAI_API_KEY=...", "credentials"), SessionStopped("bad key", "auth")):
        assert is_user_error(exc), exc
    for exc in (RuntimeError("x"), KeyError("x"), SessionStopped("the provider failed", "provider_error")):
        assert not is_user_error(exc), exc


def test_the_failure_record_of_a_user_error_is_its_message():
    assert failure(ConfigError("split.train must be >= 0")) == {"error": "split.train must be >= 0"}
    try:
        raise ValueError("a bug")
    except ValueError as exc:
        record = failure(exc)
    assert record["error"] == "ValueError: a bug" and "Traceback" in record["traceback"]
