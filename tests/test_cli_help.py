"""`clo --help`: clo's own name, every config group of conf/ with each option and its line (the
option file's first comment), the command line's choice marked, no schema node, no config dump."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from clo.cli import UNLISTED_GROUPS, first_comment
from clo.config import CONF_DIR

REPO = Path(__file__).resolve().parent.parent


def clo_help(*overrides: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run([sys.executable, "-m", "clo", *overrides, "--help"], capture_output=True, text=True,
                          env=env, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def option_files() -> list[Path]:
    return [p for p in sorted(CONF_DIR.rglob("*.yaml")) if p.parent != CONF_DIR
            and p.parent.relative_to(CONF_DIR).as_posix() not in UNLISTED_GROUPS]


def test_every_option_file_has_a_first_comment_line():
    missing = [str(p.relative_to(CONF_DIR)) for p in option_files() if len(first_comment(p)) < 20]
    assert not missing, f"give these a one-line summary as their first comment: {missing}"


def test_help_lists_groups_and_options_under_clos_name():
    text = clo_help("task=close_drawer")
    assert text.startswith("clo: ") and "powered by Hydra" not in text
    assert "_schema" not in text
    for path in option_files():
        group = path.parent.relative_to(CONF_DIR).as_posix()
        assert f"\n{group}:\n" in text, group
        assert f" {path.stem}  " in text and first_comment(path) in text, path
    lines = text.splitlines()
    assert any(line.startswith("  * close_drawer ") for line in lines)  # the command line's choice
    assert not any(line.startswith("  * open_drawer ") for line in lines)
    assert "clo --cfg job" in text and "README.md" in text
    assert "defaults:" not in text and "runtime:" not in text  # no composed config
