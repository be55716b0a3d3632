"""Run the agent's commands in the policy sandbox (never in our process): Python snippets
(``run_python``, the tool loop) and bash commands (``run_bash``, mini-swe-agent).

Reuses :func:`clo.runtime.sandbox.build_command` (bwrap / unshare / plain fallback, picked as for
policies): no network, a cleared environment without API keys, rlimits (memory, CPU, file size,
processes), a private scratch dir as HOME, a wall-clock timeout after which the whole process
group is killed. Only the command's tail is changed: ``_pyrunner.py`` runs instead of the policy
child. ``run_python`` sees the workspace read-only; ``run_bash`` works in it: the workspace is
writable except its managed entries (interface, demos, feedback) and the archive it links to,
which stay read-only.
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
from typing import Optional

from clo.runtime.policy_error import host_paths_hidden, python_places
from clo.runtime.sandbox import CHILD_SCRIPT, SandboxConfig, _pick_uid, build_command

RUNNER = Path(__file__).resolve().parent / "_pyrunner.py"
#: workspace entries a bash command may read but not change (the method writes them)
READ_ONLY_ENTRIES = ("interface.md", "interface.json", "demos", "feedback")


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
    """``code`` as ``__main__`` with the workspace (read-only) as working directory."""
    workspace = Path(workspace).resolve()
    cfg = SandboxConfig(memory_mb=memory_mb, cpu_s=int(timeout_s) + 5, fsize_mb=16, backend=backend,
                        extra_ro_binds=tuple(_read_binds(workspace)))
    return _run(["--mode", "python"], code, workspace, workspace, cfg, timeout_s)


def run_bash(command: str, workspace: Path, home: Path, *, timeout_s: float = 60.0, backend: str = "auto",
             memory_mb: int = 4096, uid: Optional[int] = None) -> PyResult:
    """``bash -c command`` in the workspace (writable but for ``READ_ONLY_ENTRIES`` and the archive).

    ``home`` persists between the commands of a session; ``uid`` (root only): the uid the
    commands run as, which owns the writable part of the workspace (see ``own_workspace``)."""
    workspace = Path(workspace).resolve()
    ro = _read_binds(workspace) + [str(workspace / e) for e in READ_ONLY_ENTRIES if (workspace / e).exists()]
    cfg = SandboxConfig(memory_mb=memory_mb, cpu_s=int(timeout_s) + 5, fsize_mb=64, backend=backend,
                        extra_ro_binds=tuple(ro), extra_rw_binds=(str(workspace),), sandbox_uid=uid)
    return _run(["--mode", "bash"], command, RUNNER.parent, workspace, cfg, timeout_s, home=home)


def session_uid(backend: str) -> Optional[int]:
    """The uid a session's bash commands run as (root with a working uid drop), else None."""
    return _pick_uid(SandboxConfig(backend=backend), backend)


def own_workspace(workspace: Path, uid: int) -> None:
    """Give ``uid`` the writable part of the workspace: its root, policy/ and the agent's files."""
    workspace = Path(workspace)
    os.chown(workspace, uid, uid)
    for entry in workspace.iterdir():
        if entry.name in READ_ONLY_ENTRIES or entry.name == "archive" or entry.is_symlink():
            continue
        os.chown(entry, uid, uid)
        if entry.is_dir():
            for dirpath, dirnames, filenames in os.walk(entry):
                for name in dirnames + filenames:
                    os.lchown(os.path.join(dirpath, name), uid, uid)


def _read_binds(workspace: Path) -> list[str]:
    binds = [str(RUNNER.parent)]
    archive = workspace / "archive"
    if archive.exists():
        binds.append(os.path.realpath(archive))
    return binds


def _run(mode: list[str], text: str, bound: Path, workspace: Path, cfg: SandboxConfig, timeout_s: float,
         home: Optional[Path] = None) -> PyResult:
    """Spawn ``_pyrunner.py`` in the sandbox (``bound``: build_command's read-only policy dir) with
    ``text`` on stdin, working in ``workspace``; kill its process group at the end."""
    scratch = Path(tempfile.mkdtemp(prefix="clo-agent-cmd-"))
    home = home or scratch / "home"
    cmd = build_command(["--run-command"], bound, home, cfg)
    try:
        i = cmd.argv.index(str(CHILD_SCRIPT))
        argv = cmd.argv[:i] + [str(RUNNER), *mode, "--workspace", str(workspace),
                               "--limits", json.dumps(cmd.limits, separators=(",", ":"))]
        with tempfile.TemporaryFile() as out:
            proc = subprocess.Popen(argv, env=cmd.env, stdin=subprocess.PIPE, stdout=out,
                                    stderr=subprocess.STDOUT, start_new_session=True)
            timed_out = False
            try:
                proc.communicate(text.encode(), timeout=timeout_s)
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
            output = out.read(4 * 1024 * 1024).decode("utf-8", "replace")
        # the output goes into the next prompt: paths as the agent knows them, no host directory
        output = host_paths_hidden(output, {str(workspace): ".", str(workspace / "archive"): "archive",
                                            str(home): "~", str(scratch): "<tmp>",
                                            str(RUNNER.parent): "<clo>", **python_places()})
        return PyResult(proc.returncode, output, timed_out, cmd.backend)
    finally:
        cmd.run_cleanup()
        shutil.rmtree(scratch, ignore_errors=True)
