"""Run directory records: results.parquet (one row per episode) and run.json (status, provenance)."""
from __future__ import annotations

import hashlib
import json
import os
import platform
import re
import socket
import subprocess
import time
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

if TYPE_CHECKING:
    from clo.runtime.episode import EpisodeResult

#: run.json ``outcome`` of a finished iterative run: a generation was selected and tested, or the agent
#: never wrote an executable policy within its budget (then also the Test rows' ``error_kind``; the
#: tables count such a run 0/N)
POLICY_SELECTED = "policy_selected"
NO_EXECUTABLE = "no_executable_policy"

#: a run's identity columns come first, up to "generation" (``clo.method.setup.identity``; ``agent`` is the
#: scaffold option, ``model`` the LLM backend option)
RESULT_COLUMNS = ["run_id", "experiment", "task", "obs", "ref", "model", "agent", "method", "replicate",
                  "generation", "split", "case_id", "seed", "success", "steps", "horizon", "error", "sim_s", "policy_s",
                  "llm_calls", "prompt_tokens", "completion_tokens", "cost_usd"]
#: recorded besides clo's own requirements (pyproject.toml, extras included): what those bring in and run
RUNTIME_PACKAGES = ["openai", "httpx", "tiktoken", "joblib", "submitit", "robocasa"]


def atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


RUNTIME_ONLY_KEYS = ("runtime", "resume", "dry_run")  # change how a run executes, not what it computes
#: budget keys of the whole sweep: raising the sweep cap and rerunning resumes the runs it stopped
SWEEP_BUDGET_KEYS = ("sweep_cost_usd", "sweep_ledger")


CONFIG_FILE = "config.json"  # in the run directory: the config its digest covers


def digested_config(cfg) -> dict:
    """Everything that determines a run's results: the resolved config less the runtime knobs."""
    from omegaconf import OmegaConf
    data = OmegaConf.to_container(cfg, resolve=True)
    for key in RUNTIME_ONLY_KEYS:
        data.pop(key, None)
    for key in SWEEP_BUDGET_KEYS:
        (data.get("budget") or {}).pop(key, None)
    return json.loads(json.dumps(data, default=str))


def digest_of(config: dict) -> str:
    """Digest of a :func:`digested_config` result."""
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:16]


def config_digest(cfg) -> str:
    """Digest of :func:`digested_config`."""
    return digest_of(digested_config(cfg))


def _flat(data, prefix: str = "") -> dict:
    if not isinstance(data, dict):
        return {prefix: data}
    out = {}
    for k, v in data.items():
        out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def config_changes(old: dict, new: dict) -> list[str]:
    """``key: old -> new`` for every dotted key whose value differs (``<unset>`` where absent)."""
    a, b = _flat(old), _flat(new)
    unset = "<unset>"
    return [f"{k}: {json.dumps(a.get(k, unset))} -> {json.dumps(b.get(k, unset))}"
            for k in sorted(set(a) | set(b)) if a.get(k, unset) != b.get(k, unset)]


def recorded_packages() -> list[str]:
    """clo, every distribution its metadata requires (any extra) and RUNTIME_PACKAGES, by name."""
    try:
        required = metadata.requires("clo") or []
    except metadata.PackageNotFoundError:
        required = []
    names = [re.split(r"[\s\[<>=!~;]", r, maxsplit=1)[0] for r in required]
    return list(dict.fromkeys(["clo", *(n for n in names if n and n != "clo"), *RUNTIME_PACKAGES]))


def package_versions() -> dict[str, str]:
    """Each recorded package's installed version (``importlib.metadata``: nothing is imported)."""
    out = {}
    for p in recorded_packages():
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = "not installed"
    out["python"] = platform.python_version()
    return out


def git_commit() -> str | None:
    try:
        root = Path(__file__).resolve().parent.parent
        return subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def read_results(path: Path) -> pd.DataFrame:
    """Read a ``results.parquet``. pyarrow opens the file itself: ``pd.read_parquet(path)`` hands
    it a Python file object, whose pre-buffered reads run on pyarrow's IO threads and call back
    into Python; those threads can outlive the read, and at interpreter exit the process then
    aborts (SIGABRT, "terminate called without an active exception"; apache/arrow#34314)."""
    import pyarrow.parquet as pq

    return pq.read_table(os.fspath(path)).to_pandas()


def write_results(df: pd.DataFrame, path: Path) -> None:
    """Write a ``results.parquet`` atomically, pyarrow writing the file itself (see read_results)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tmp = Path(path).with_name(Path(path).name + ".tmp")
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), os.fspath(tmp))
    os.replace(tmp, path)


def read_run_json(run_dir: Path) -> dict | None:
    p = Path(run_dir) / "run.json"
    return json.loads(p.read_text()) if p.exists() else None


class RunRecorder:
    """Accumulates episode rows and keeps results.parquet and run.json current on disk."""

    def __init__(self, run_dir: Path, identity: dict, info: dict, resume: bool = False):
        self.run_dir = Path(run_dir)
        self.identity = identity
        self.rows: list[dict] = []
        previous = read_run_json(self.run_dir) if resume else None
        if previous and (self.run_dir / "results.parquet").exists():
            df = read_results(self.run_dir / "results.parquet")
            self.rows = df.drop(columns=[c for c in ("selected", "first_executable") if c in df]).to_dict("records")
        self.info = {**identity, **info, "status": "running", "started_at": time.time(),
                     "versions": package_versions(), "git_commit": git_commit(),
                     "pid": os.getpid(), "host": socket.gethostname()}  # lets the analysis tell running from killed
        if previous:
            self.info["resumed_from"] = {k: previous.get(k) for k in ("status", "started_at", "finished_at")}
        self.write_run_json()

    def keep_generations(self, generations: set[int]) -> None:
        """Drop rows of generations that did not complete (they are evaluated again)."""
        self.rows = [r for r in self.rows if r["generation"] in generations]

    def has(self, generation: int, split: str) -> bool:
        return any(r["generation"] == generation and r["split"] == split for r in self.rows)

    def add(self, generation: int, split: str, results: list[EpisodeResult], usage=None, **extra) -> None:
        for r in results:
            self.rows.append({
                **self.identity, "generation": generation, "split": split, "case_id": r.case.case_id,
                "seed": r.case.seed, "success": bool(r.success), "steps": r.steps, "horizon": r.horizon,
                "error": r.error, "error_kind": r.error_kind, "sim_s": r.sim_s, "policy_s": r.policy_s,
                "llm_calls": getattr(usage, "llm_calls", 0), "prompt_tokens": getattr(usage, "prompt_tokens", 0),
                "completion_tokens": getattr(usage, "completion_tokens", 0),
                "cost_usd": float(getattr(usage, "cost_usd", 0.0)), **extra,
            })
        self.flush()

    def frame(self) -> pd.DataFrame:
        df = pd.DataFrame(self.rows)
        if df.empty:
            return pd.DataFrame(columns=RESULT_COLUMNS)
        return df

    def flush(self, selected: int | None = None, first_executable: int | None = None) -> None:
        df = self.frame()
        if not df.empty:
            df["selected"] = df["generation"] == selected if selected is not None else False
            df["first_executable"] = df["generation"] == first_executable if first_executable is not None else False
        write_results(df, self.run_dir / "results.parquet")

    def write_run_json(self, **updates) -> None:
        self.info.update(updates)
        atomic_write_text(self.run_dir / "run.json", json.dumps(self.info, indent=1, default=str))

    def finish(self, status: str, **updates) -> None:
        self.write_run_json(status=status, finished_at=time.time(),
                            wall_s=round(time.time() - self.info["started_at"], 1), **updates)
