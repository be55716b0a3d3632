"""One job: a run directory, its records (``records``), the config checks (``validate``) and the
runner (``runner.run_job``) that the CLI and the archive builder call."""
from __future__ import annotations

from pathlib import Path


def absolute(path: str | Path, original_cwd: Path) -> Path:
    """A path of the config: relative ones are relative to the directory clo was started in."""
    path = Path(path)
    return path if path.is_absolute() else Path(original_cwd) / path
