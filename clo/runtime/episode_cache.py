"""Episodes shared by the runs of a sweep (``runtime.episode_cache=DIR``).

An episode is a function of the policy package, its case and everything that builds the scene and
the observations: the task, horizon, observation and sandbox settings, the interface the policy
reads, clo's own source and the simulator's versions. A run whose policy is byte-identical to one
another run already evaluated on a case (the replicates of a deterministic agent; a reference
condition that reused nothing) takes that episode from here instead of simulating it again.

Entries are ``.npz`` files (one per episode, written atomically as each episode ends, read with
``allow_pickle=False``: nothing in the cache can run code in this process). Runs that record videos,
and Train evaluations with key frames, bypass the cache.

The same store, inside a run directory and not bound to clo's code (``code_bound=False``), is the
run's *episode journal* (``run_dir/episodes/``): an evaluation interrupted after k of its n episodes
resumes with the n - k it had left, as a resumed run keeps its completed generations.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
from dataclasses import fields
from functools import lru_cache
from pathlib import Path

import numpy as np

from clo.runtime.episode import EpisodeResult
from clo.sim.cases import Case

SCALARS = [f.name for f in fields(EpisodeResult) if f.name not in ("case", "trace", "video", "frames")]


@lru_cache(maxsize=1)
def code_digest() -> str:
    """SHA-256 over clo's package files (sources and templates) and the interpreter's and
    simulator's versions, so an entry written by other code, committed or not, is never read."""
    import mujoco
    import robosuite

    root = Path(__file__).resolve().parents[1]
    versions = f"python {sys.version} mujoco {mujoco.__version__} robosuite {robosuite.__version__} numpy {np.__version__}"
    h = hashlib.sha256(versions.encode())
    for p in sorted(root.rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts and p.suffix in (".py", ".xml", ".json", ".md"):
            h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


class EpisodeCache:
    def __init__(self, root: Path, context: dict, code_bound: bool = True):
        self.root = Path(root)
        code = code_digest() if code_bound else "any"
        blob = json.dumps({"context": context, "code": code}, sort_keys=True, default=str)
        self.context = hashlib.sha256(blob.encode()).hexdigest()[:32]

    def path(self, policy_digest: str, case: Case) -> Path:
        """``policy_digest``: the package's digest (the journal prefixes the evaluation's label)."""
        key = hashlib.sha256(f"{self.context}/{policy_digest}/{case}".encode()).hexdigest()
        return self.root / key[:2] / f"{key}.npz"

    def get(self, policy_digest: str, case: Case) -> EpisodeResult | None:
        path = self.path(policy_digest, case)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                trace = {k[6:]: z[k] for k in z.files if k.startswith("trace_")}
        except (OSError, ValueError, KeyError):  # absent, or a torn entry: simulate again
            return None
        if "phase" in trace:
            trace["phase"] = [str(p) for p in trace["phase"]]
        return EpisodeResult(case=case, trace=trace, **{k: meta[k] for k in SCALARS if k in meta})

    def put(self, policy_digest: str, result: EpisodeResult) -> None:
        if result.error_kind in ("timeout", "crash"):
            return  # may be this machine's load or memory, not the code: never shared
        path = self.path(policy_digest, result.case)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {k: getattr(result, k) for k in SCALARS}
        trace = {f"trace_{k}": np.asarray(v, dtype=str if k == "phase" else None) for k, v in result.trace.items()}
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.savez_compressed(f, meta=np.array(json.dumps(meta, default=_plain)), **trace)
        os.replace(tmp, path)


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")
