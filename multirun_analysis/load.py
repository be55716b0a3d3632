"""Find run directories (``run.json`` + ``results.parquet``) and build one tidy DataFrame."""

from __future__ import annotations

import json
import os
import re
import socket
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from clo.job.records import RESULT_COLUMNS, read_results

from .catalog import default_role, infer_agent, model_label

RUN_JSON = "run.json"
RESULTS = "results.parquet"

HYDRA_DIR = ".hydra"
NO_EXECUTABLE_ERROR = "no generation produced an executable policy"
# The run's identity: results.parquet's leading columns (clo's RESULT_COLUMNS up to "generation"),
# which run.json holds as well. results.parquet wins, run.json fills gaps.
IDENTITY: tuple[str, ...] = tuple(RESULT_COLUMNS[:RESULT_COLUMNS.index("generation")])
TEXT_COLUMNS: tuple[str, ...] = (*(c for c in IDENTITY if c != "replicate"), "case_id")
# run.json's generation numbers, joined onto every row as nullable integers.
RUN_GENERATIONS: tuple[str, ...] = ("generations", "first_executable_generation", "selected_generation")
# run.json keys joined onto every episode row (all other keys are ignored).
RUN_FIELDS: tuple[str, ...] = (*IDENTITY, "status", "outcome", "task_role", *RUN_GENERATIONS)
REQUIRED_COLUMNS: tuple[str, ...] = ("generation", "split", "case_id", "success")
# Used when neither file has the value (a contract violation, but keep going).
DEFAULTS: dict[str, Any] = {
    "experiment": "", "obs": "full", "ref": "none", "model": "", "method": "iterative",
    "replicate": 0,
}


@dataclass(frozen=True)
class SkippedRun:
    """A run directory that is not counted: ``reason`` is short (the skipped-runs line),
    ``detail`` says why at length (the run.json error, interrupted, ...) for the runs-not-counted
    table; the identity fields come from run.json (or .hydra/config.yaml) where it has them."""

    path: Path
    reason: str
    status: str = ""
    detail: str = ""
    task: str = ""
    obs: str = ""
    ref: str = ""
    model: str = ""
    agent: str = ""
    method: str = ""
    experiment: str = ""

    def __str__(self) -> str:
        return f"{self.path} ({self.reason})"

    @property
    def why(self) -> str:
        return self.detail or self.reason


class NoRunsError(ValueError):
    """No usable run was found below the given directories."""


def format_skipped(skipped: list[SkippedRun], limit: int = 20) -> str:
    """``"skipped 2 runs: PATH (reason), PATH (reason)"`` (at most ``limit`` listed)."""
    n = len(skipped)
    text = f"skipped {n} run{'' if n == 1 else 's'}: " + ", ".join(str(s) for s in skipped[:limit])
    return text + (f", ... and {n - limit} more" if n > limit else "")


def _short(e: BaseException) -> str:
    first = (str(e).strip().splitlines() or [""])[0]
    return f"{type(e).__name__}: {first[:200]}"


def _natural_key(path: Path) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", str(path))]


def _one_line(text: object, limit: int = 300) -> str:
    line = " ".join(str(text or "").split())
    return line if len(line) <= limit else line[:limit] + "..."


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OSError, OverflowError, ValueError):
        return False
    return True


def running_detail(meta: dict[str, Any]) -> str:
    """Is a run whose run.json says ``running`` still running, or was it interrupted?"""
    pid, host = meta.get("pid"), meta.get("host")
    if not isinstance(pid, int) or pid <= 0:
        return "status running and run.json has no process id: interrupted, or still running"
    if host and host != socket.gethostname():
        return f"status running on host {host} (process {pid}): cannot check from here whether it is alive"
    if _pid_alive(pid):
        return f"still running (process {pid})"
    return f"interrupted: status running but its process {pid} is gone"


def failed_detail(meta: dict[str, Any]) -> str:
    error = _one_line(meta.get("error")) or "failed (run.json records no error)"
    if NO_EXECUTABLE_ERROR in error and "not because of the agent" not in error:
        error += (" [recorded before such runs counted as results: rerun the same command in this "
                  "directory to record it as 0/N]")
    return error


def _identity(meta: dict[str, Any]) -> dict[str, str]:
    out = {k: "" if meta.get(k) is None else str(meta.get(k))
           for k in ("task", "obs", "ref", "model", "agent", "method", "experiment")}
    if not out["agent"] and out["model"]:
        out["agent"] = infer_agent(out["model"])  # a run recorded before runs named their agent
    return out


def _agent_option(target: object) -> str:
    """The ``agent=`` option whose class is ``target`` (a Hydra config's ``agent._target_``)."""
    from clo.agents.config import agent_option  # loads no simulator; only for jobs that never started

    return agent_option(target)


def _hydra_identity(job_dir: Path) -> dict[str, str]:
    """task/obs/ref/model/agent of a Hydra job directory from its .hydra/config.yaml (best effort)."""
    try:
        import yaml

        cfg = yaml.safe_load((job_dir / HYDRA_DIR / "config.yaml").read_text(encoding="utf-8")) or {}
    except Exception:  # noqa: BLE001 - identity is a courtesy; the row is listed either way
        return {}
    pick = {"task": ("task", "name"), "obs": ("obs", "option"), "ref": ("ref", "name"),
            "model": ("model", "name"), "method": ("method", "name")}
    out = {}
    for key, (group, field) in pick.items():
        node = cfg.get(group) if isinstance(cfg, dict) else None
        if isinstance(node, dict) and node.get(field) is not None:
            out[key] = str(node.get(field))
    if isinstance(cfg, dict) and cfg.get("experiment"):
        out["experiment"] = str(cfg["experiment"])
    agent = cfg.get("agent") if isinstance(cfg, dict) else None
    out["agent"] = _agent_option(agent.get("_target_")) if isinstance(agent, dict) else ""
    if not out["agent"] and out.get("model"):
        out["agent"] = infer_agent(out["model"])
    return out


def model_id(meta: dict[str, Any], run_dir: Path) -> str:
    """The model a run's agent used, as tables name it: run.json ``model_id``, else the litellm
    model string of ``.hydra/config.yaml`` (``model.model``, e.g. ``openai/gpt-4.1``), else the
    ``model=`` option (``synth``, ``replay``)."""
    if meta.get("model_id"):
        return str(meta["model_id"])
    try:
        import yaml

        cfg = yaml.safe_load((run_dir / HYDRA_DIR / "config.yaml").read_text(encoding="utf-8")) or {}
        got = cfg["model"]["model"]
    except Exception:  # noqa: BLE001 - a run without a readable Hydra config names its option
        got = None
    return str(got) if got else str(meta.get("model") or "")


def discover(dirs: Iterable[str | os.PathLike[str]]) -> tuple[list[Path], list[SkippedRun]]:
    """Run directories (those holding ``run.json``) at or below each of ``dirs``.

    The search does not descend into a run directory or into hidden directories. A Hydra job
    directory (``.hydra/``) without ``run.json`` is returned as skipped: its job stopped before its
    run started (a bad config, a missing API key or archive, a killed job).
    """
    found: dict[Path, Path] = {}  # resolved -> as found (for messages)
    missing: list[SkippedRun] = []
    for d in dirs:
        top = Path(d)
        if top.is_file() and top.name == RUN_JSON:
            found.setdefault(top.parent.resolve(), top.parent)
            continue
        if not top.is_dir():
            missing.append(SkippedRun(top, "no such directory"))
            continue
        hits: list[Path] = []
        for root, dirnames, files in os.walk(top):
            if RUN_JSON in files:
                hits.append(Path(root))
                dirnames[:] = []
            else:
                if HYDRA_DIR in dirnames and (Path(root) / HYDRA_DIR / "config.yaml").is_file():
                    missing.append(SkippedRun(Path(root), "no run.json", status="not started",
                                              detail="no run.json: the job stopped before its run started "
                                                     "(bad config, missing API key or archive, killed?); "
                                                     "see the job's log", **_hydra_identity(Path(root))))
                dirnames[:] = [n for n in dirnames if not n.startswith(".")]
        for h in sorted(hits, key=_natural_key):
            found.setdefault(h.resolve(), h)
    return list(found.values()), missing


def _read_run_json(path: Path) -> dict[str, Any]:
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    if not isinstance(data, dict):
        raise ValueError("not a JSON object")
    return data


def _to_bool(s: pd.Series) -> pd.Series:
    if pd.api.types.is_bool_dtype(s):
        return s.fillna(False).astype(bool)
    if s.dtype == object or pd.api.types.is_string_dtype(s):
        low = s.astype("string").str.strip().str.lower()
        return low.isin(["true", "1", "yes"]).fillna(False).astype(bool)
    return s.fillna(0).astype(bool)


def _load_one(run_dir: Path) -> pd.DataFrame | SkippedRun:
    try:
        meta = _read_run_json(run_dir / RUN_JSON)
    except (OSError, ValueError) as e:
        return SkippedRun(run_dir, f"run.json unreadable: {_short(e)}")
    status = meta.get("status")
    ident = _identity(meta)
    if status != "done":
        detail = (failed_detail(meta) if status == "failed" else running_detail(meta) if status == "running"
                  else f"status {status}: {meta['outcome_reason']}" if meta.get("outcome_reason") else f"status {status}")
        return SkippedRun(run_dir, f"status {status}", status=str(status), detail=detail, **ident)

    def skip(reason: str) -> SkippedRun:
        return SkippedRun(run_dir, reason, status=str(status), **ident)

    results = run_dir / RESULTS
    if not results.is_file():
        return skip(f"{RESULTS} missing")
    try:
        df = read_results(results)
    except Exception as e:  # noqa: BLE001 - any reader failure means "unreadable"
        return skip(f"{RESULTS} unreadable: {_short(e)}")
    lacking = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if lacking:
        return skip(f"{RESULTS} lacks columns {', '.join(lacking)}")
    if df.empty:
        return skip(f"{RESULTS} has no rows")
    return _tidy(df.copy(), meta, run_dir)


def _identity_fill(col: str, meta: dict[str, Any], df: pd.DataFrame, run_dir: Path) -> Any:
    """The value of identity column ``col`` where results.parquet lacks it: run.json's, else a default
    (the run directory's name for ``run_id``; for ``agent``, the one its model implies)."""
    fill = meta.get(col, DEFAULTS.get(col, ""))
    if col == "run_id" and fill in (None, ""):
        return run_dir.name
    if col == "agent" and fill in (None, ""):  # recorded before runs named their agent
        return infer_agent(str(df["model"].iloc[0]) if "model" in df.columns and len(df) else "")
    return fill


def _tidy(df: pd.DataFrame, meta: dict[str, Any], run_dir: Path) -> pd.DataFrame:
    for col in IDENTITY:
        fill = _identity_fill(col, meta, df, run_dir)
        if col == "agent" and col in df.columns:  # an empty agent is a missing one
            df[col] = df[col].where(df[col].astype("string").fillna("") != "", fill)
        if col not in df.columns:
            df[col] = fill
        elif fill is not None:
            df[col] = df[col].where(df[col].notna(), fill)
    task = str(df["task"].iloc[0]) if "task" in df.columns and len(df) else ""
    df["status"] = meta.get("status")
    df["outcome"] = str(meta.get("outcome") or "")  # policy_selected, no_executable_policy, ...
    df["task_role"] = meta.get("task_role") or default_role(task)
    for col in RUN_GENERATIONS:
        df[col] = pd.array([meta.get(col)] * len(df), dtype="Int64")
    df["train_cases"] = pd.array([(meta.get("cases") or {}).get("train")] * len(df), dtype="Int64")  # = demos
    df["run_dir"] = str(run_dir)
    df["model_id"] = model_id(meta, run_dir) or str(df["model"].iloc[0])
    df["model_label"] = model_label(str(df["model_id"].iloc[0]), str(df["agent"].iloc[0]),
                                    str(df["method"].iloc[0]))

    df["generation"] = pd.to_numeric(df["generation"], errors="coerce").fillna(0).astype(int)
    df["replicate"] = pd.to_numeric(df["replicate"], errors="coerce").fillna(0).astype(int)
    df["split"] = df["split"].astype(str).str.strip().str.lower()
    df["success"] = _to_bool(df["success"])
    for flag, gen_key in (("selected", "selected_generation"),
                          ("first_executable", "first_executable_generation")):
        if flag in df.columns:
            df[flag] = _to_bool(df[flag])
        else:
            gen = meta.get(gen_key)
            df[flag] = (df["generation"] == int(gen)) if gen is not None else False
    for col in TEXT_COLUMNS:
        df[col] = df[col].astype(str)
    return df


def load_runs(dirs: Iterable[str | os.PathLike[str]]) -> tuple[pd.DataFrame, list[SkippedRun]]:
    """All usable runs below ``dirs`` as one tidy frame (one row per episode).

    Columns: everything in results.parquet, plus ``status``, ``outcome``, ``task_role``, ``generations``,
    ``first_executable_generation``, ``selected_generation`` from run.json, ``model_id`` (see
    ``model_id``), ``model_label`` (model and agent as row labels name them: ``catalog.model_label``;
    the tables group by it) and ``run_dir``. ``agent`` is inferred from ``model`` for runs recorded
    before runs named it (``catalog.infer_agent``).
    ``selected``/``first_executable`` are derived from run.json when the parquet lacks them.
    Runs that are not ``done`` or whose results cannot be read are returned in ``skipped``.
    """
    run_dirs, skipped = discover(dirs)
    frames: list[pd.DataFrame] = []
    for run_dir in run_dirs:
        got = _load_one(run_dir)
        if isinstance(got, SkippedRun):
            skipped.append(got)
        else:
            frames.append(got)
    if not frames:
        return pd.DataFrame(columns=[*REQUIRED_COLUMNS, *RUN_FIELDS, "run_dir", "model_id", "model_label"]), skipped
    return pd.concat(frames, ignore_index=True), skipped
