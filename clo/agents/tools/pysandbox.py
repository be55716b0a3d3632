"""Run the agent's Python snippets in the policy sandbox (never in our process).

Reuses :func:`clo.runtime.sandbox.build_command` (bwrap / unshare / plain fallback, picked as for
policies): no network, a cleared environment without API keys, rlimits (memory, CPU, file size,
processes), the workspace bound read-only at its own path (plus the archive it links to), a
private scratch dir as the only writable place, a wall-clock timeout after which the whole
process group is killed. Only the command's tail is changed: ``_pyrunner.py`` runs instead of the
policy child.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from clo.runtime.sandbox import CHILD_SCRIPT, SandboxConfig, build_command

RUNNER = Path(__file__).resolve().parent / "_pyrunner.py"


@dataclass
class PyResult:
    returncode: int
    output: str
    timed_out: bool
    backend: str

    def text(self, limit: int = 12000) -> str:
        out = self.output
        if len(out) > limit:
            out = out[: limit // 2] + f"\n... [{len(self.output) - limit} characters cut] ...\n" + out[-limit // 2:]
        status = "timed out (killed)" if self.timed_out else f"exit status {self.returncode}"
        return f"[{status}]\n{out}" if out else f"[{status}, no output]"


def run_python(code: str, workspace: Path, *, timeout_s: float = 60.0, backend: str = "auto",
               memory_mb: int = 4096) -> PyResult:
    workspace = Path(workspace).resolve()
    extra = [str(RUNNER.parent)]
    archive = workspace / "archive"
    if archive.exists():
        extra.append(os.path.realpath(archive))
    scratch = Path(tempfile.mkdtemp(prefix="clo-agent-py-"))
    cfg = SandboxConfig(memory_mb=memory_mb, cpu_s=int(timeout_s) + 5, fsize_mb=16, backend=backend,
                        extra_ro_binds=tuple(extra))
    cmd = build_command(["--run-python"], workspace, scratch / "home", cfg)
    try:
        i = cmd.argv.index(str(CHILD_SCRIPT))
        argv = cmd.argv[:i] + [str(RUNNER), "--workspace", str(workspace),
                               "--limits", json.dumps(cmd.limits, separators=(",", ":"))]
        with tempfile.TemporaryFile() as out:
            proc = subprocess.Popen(argv, env=cmd.env, stdin=subprocess.PIPE, stdout=out,
                                    stderr=subprocess.STDOUT, start_new_session=True)
            timed_out = False
            try:
                proc.communicate(code.encode(), timeout=timeout_s)
            except subprocess.TimeoutExpired:
                timed_out = True
            finally:
                if proc.poll() is None or timed_out:
                    try:
                        os.killpg(proc.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                proc.wait()
            out.seek(0)
            text = out.read(4 * 1024 * 1024).decode("utf-8", "replace")
        return PyResult(proc.returncode, text, timed_out, cmd.backend)
    finally:
        cmd.run_cleanup()
        shutil.rmtree(scratch, ignore_errors=True)
