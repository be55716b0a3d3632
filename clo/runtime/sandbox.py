"""How the policy child is launched: its limits (``SandboxConfig``), command line and environment.

Which backend runs it (``bwrap``, ``unshare``, ``none``) and what each isolates: :mod:`clo.runtime.backends`.

Resource limits are applied by the trusted child code to itself *before* numpy or the policy
is imported (see ``child.apply_rlimits``), not via ``preexec_fn``: ``preexec_fn`` is unsafe in
a multi-threaded parent (the parent runs one stderr-drain thread per policy process, and the
episode runner may use threads) and it would add nothing, because a process may lower its own
limits at any time and only a privileged process can raise them, which is exactly the case
(root without bwrap) where preexec limits could be raised too.

RLIMIT_NPROC counts all processes *and threads* of a uid, system-wide. Under bwrap and unshare
as root each PolicyProcess gets its own uid (200000 + a per-process counter), so the limit is a
per-sandbox cap (default 64 tasks: the child itself, a few helper threads, and room for a
small worker pool) and concurrent sandboxes do not eat each other's quota. Under ``none`` as
root the kernel does not enforce NPROC at all; what holds there is killing the process group
plus a best-effort kill of all descendants found in /proc (bwrap and unshare: killing the
namespace's pid 1 kills every process in it, including ones that escaped the process group
with setsid).
"""
from __future__ import annotations

import functools
import itertools
import json
import logging
import os
import shutil
import sys
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional, Union

from clo.runtime.backends import (BACKENDS, TMPFS_MB, UID_BASE, UID_SPAN, available_backends,
                                  base_ro_args, cap_args, is_root, isolation, ns_args,
                                  resolve_backend, setpriv_args, setpriv_drop_works, unshare_argv,
                                  unshare_ops, unshare_works)

log = logging.getLogger(__name__)

__all__ = ["SandboxConfig", "SandboxCommand", "child_env", "build_command", "describe",
           "runtime_dir", "CHILD_SCRIPT", "OBSERVATION_SCRIPT"]

RUNTIME_DIR = Path(__file__).resolve().parent
CHILD_SCRIPT = RUNTIME_DIR / "child.py"
#: the policy-facing observation class; the child loads it by path (bound read-only)
OBSERVATION_SCRIPT = RUNTIME_DIR.parent / "obs" / "observation.py"

#: Environment variables that cap the thread pools of numeric libraries.
THREAD_CAPS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
               "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "BLIS_NUM_THREADS",
               "RAYON_NUM_THREADS", "TF_NUM_INTRAOP_THREADS", "TF_NUM_INTEROP_THREADS")

_uid_counter = itertools.count()


def runtime_dir() -> Path:
    return RUNTIME_DIR


@dataclass
class SandboxConfig:
    """Knobs of the policy sandbox (all limits apply to one PolicyProcess).

    The defaults of ``memory_mb``, the three timeouts and ``backend`` are a run's
    (``clo.config.RuntimeConfig`` takes them from here); :meth:`from_runtime` builds the
    config of a run from its ``cfg.runtime``."""

    memory_mb: int = 4096           #: RLIMIT_AS (address space) of the child
    cpu_s: int = 600                #: RLIMIT_CPU of the child process (its whole lifetime)
    fsize_mb: int = 64              #: RLIMIT_FSIZE: largest file the child may write
    nproc: int = 64                 #: RLIMIT_NPROC (tasks of the sandbox uid), see module doc
    nofile: int = 256               #: RLIMIT_NOFILE
    step_timeout_s: float = 2.0     #: wall-clock limit of one reset()/act() call
    episode_timeout_s: float = 300.0  #: cumulative policy wall-clock per episode (reset..reset)
    init_timeout_s: float = 20.0    #: start-up: interpreter, imports, Policy(interface)
    backend: str = "auto"           #: "auto" | "bwrap" | "unshare" | "none"
    #: bwrap/unshare as root: uid/gid the child runs as; "auto" = a fresh uid per process, None = stay
    #: root (then NPROC is not enforced and rlimits could be raised by the policy).
    sandbox_uid: Union[int, str, None] = "auto"
    close_grace_s: float = 0.5      #: close(): time given to a clean exit before SIGKILL
    tmpfs_mb: int = TMPFS_MB        #: size of the sandbox's private /tmp (bwrap, unshare)
    max_message_mb: int = 256       #: largest message parent -> child (lazy images)
    max_reply_mb: int = 16          #: largest message child -> parent (actions, tracebacks)
    #: shared-memory segment (memfd, mapped read-only by the child) for large observation
    #: arrays; the pipe then carries only their headers. 0 = everything through the pipe.
    #: Only the pages written are allocated; the mapping counts toward the child's RLIMIT_AS.
    shm_mb: int = 64
    extra_ro_binds: tuple = ()      #: more host paths the policy may read (bwrap, unshare)
    #: host paths the child may write (bwrap, unshare; an agent's workspace, never a policy's);
    #: an ``extra_ro_binds`` entry inside one stays read-only
    extra_rw_binds: tuple = ()
    extra_env: dict = field(default_factory=dict)  #: more environment variables for the child

    def __post_init__(self):
        if self.backend not in ("auto",) + BACKENDS:
            raise ValueError(f"SandboxConfig.backend must be one of auto, {', '.join(BACKENDS)}; "
                             f"got {self.backend!r}")
        for name in ("memory_mb", "cpu_s", "fsize_mb", "nproc", "nofile"):
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"SandboxConfig.{name} must be positive")
        if int(self.shm_mb) < 0:
            raise ValueError("SandboxConfig.shm_mb must be >= 0")
        for name in ("step_timeout_s", "episode_timeout_s", "init_timeout_s"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"SandboxConfig.{name} must be positive")

    @classmethod
    def from_runtime(cls, runtime) -> "SandboxConfig":
        """The sandbox of a run: ``runtime`` is its ``cfg.runtime`` (a RuntimeConfig)."""
        return cls(memory_mb=int(runtime.memory_mb), step_timeout_s=float(runtime.step_timeout_s),
                   init_timeout_s=float(runtime.init_timeout_s),
                   episode_timeout_s=float(runtime.episode_timeout_s), backend=str(runtime.sandbox))

    def rlimits(self) -> dict:
        """Limits the child applies to itself before loading anything (soft, hard)."""
        mib = 1024 * 1024
        return {
            "AS": [self.memory_mb * mib, self.memory_mb * mib],
            # soft limit -> SIGXCPU (reported), hard limit 5 s later -> SIGKILL
            "CPU": [int(self.cpu_s), int(self.cpu_s) + 5],
            "FSIZE": [self.fsize_mb * mib, self.fsize_mb * mib],
            "NPROC": [int(self.nproc), int(self.nproc)],
            "NOFILE": [int(self.nofile), int(self.nofile)],
            "CORE": [0, 0],
        }

    def to_dict(self) -> dict:
        return asdict(self)


# ----------------------------------------------------------------------------------------------
# probing what works on this machine (once per process)


def child_env(scratch_dir: Union[str, Path], config: Optional[SandboxConfig] = None,
              python: Optional[str] = None) -> dict[str, str]:
    """The child's complete environment (nothing is inherited from the parent)."""
    python = python or sys.executable
    scratch = str(scratch_dir)
    path = [os.path.dirname(os.path.abspath(python)), "/usr/local/bin", "/usr/bin", "/bin"]
    env = {
        "PATH": ":".join(dict.fromkeys(path)),
        "HOME": scratch,
        "TMPDIR": scratch,
        "USER": "policy",
        "LOGNAME": "policy",
        "LANG": "C.UTF-8",
        "LC_ALL": "C.UTF-8",
        "PYTHONHASHSEED": "0",
        "PYTHONDONTWRITEBYTECODE": "1",
        "PYTHONNOUSERSITE": "1",
        "PYTHONUNBUFFERED": "1",
        "PYTHONPATH": os.pathsep.join(_python_import_dirs()),
        "MPLBACKEND": "Agg",
        "MPLCONFIGDIR": scratch,
    }
    for var in THREAD_CAPS:
        env[var] = "1"
    if config is not None:
        env.update({str(k): str(v) for k, v in config.extra_env.items()})
    return env


@functools.lru_cache(maxsize=None)
def _python_import_dirs() -> tuple[str, ...]:
    """Directories the child needs on PYTHONPATH: where numpy lives."""
    import numpy
    return (str(Path(numpy.__file__).resolve().parent.parent),)


@functools.lru_cache(maxsize=None)
def _python_ro_paths(python: str) -> tuple[str, ...]:
    """Host paths the interpreter needs: prefixes (venv and base), the executable's dirs."""
    cands = {sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix,
             os.path.dirname(os.path.dirname(os.path.abspath(python))),
             os.path.dirname(os.path.dirname(os.path.realpath(python))),
             *_python_import_dirs()}
    cands |= {os.path.realpath(p) for p in cands}
    return tuple(sorted(c for c in cands if c and os.path.isdir(c)))


def _covered(path: str, roots) -> bool:
    return any(path == r or path.startswith(r.rstrip("/") + "/") for r in roots)


def _readable_by_others(root: Path) -> bool:
    for dirpath, dirnames, filenames in os.walk(root):
        st = os.stat(dirpath)
        if (st.st_mode & 0o005) != 0o005:
            return False
        for f in filenames:
            p = os.path.join(dirpath, f)
            try:
                st = os.stat(p)
            except OSError:
                continue  # dangling symlink
            if not st.st_mode & 0o004:
                return False
    return True


def _stage_copy(policy_dir: Path) -> Path:
    """Copy the policy dir to a root-owned world-readable temp dir (for the uid-dropped child)."""
    tmp = Path(tempfile.mkdtemp(prefix="clo-policy-"))
    dst = tmp / "policy"
    shutil.copytree(policy_dir, dst, symlinks=True,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    os.chmod(tmp, 0o755)
    for dirpath, dirnames, filenames in os.walk(dst):
        os.chmod(dirpath, 0o755)
        for f in filenames:
            p = os.path.join(dirpath, f)
            if not os.path.islink(p):
                os.chmod(p, 0o644)
    return dst


def _bind_plan(python: str, policy_dir: Path, bind_policy: Path, scratch: Path,
               config: SandboxConfig) -> list[tuple[str, str, str]]:
    """Host paths bound into the sandbox root (bwrap and unshare): ``(dest, src, "ro"|"rw")``,
    parents before children, without those already visible through ``/usr``, ``/etc`` or an
    enclosing read-only bind."""
    binds: list[tuple[str, str, str]] = []
    for p in _python_ro_paths(python):
        binds.append((p, p, "ro"))
    # the whole directory: the child's own files (child.py, child_server.py, protocol*.py)
    binds.append((str(RUNTIME_DIR), str(RUNTIME_DIR), "ro"))
    binds.append((str(OBSERVATION_SCRIPT), str(OBSERVATION_SCRIPT), "ro"))
    for p in config.extra_ro_binds:
        p = os.path.abspath(str(p))
        if os.path.exists(p):
            binds.append((p, p, "ro"))
    for p in config.extra_rw_binds:
        p = os.path.abspath(str(p))
        if os.path.exists(p):
            binds.append((p, p, "rw"))
    binds.append((str(policy_dir), str(bind_policy), "ro"))
    binds.append((str(scratch), str(scratch), "rw"))
    binds.sort(key=lambda b: (b[0].count("/"), b[0]))
    system = ["/usr", "/etc", "/proc", "/dev"]
    ro_same: list[str] = []
    out = []
    for dest, src, mode in binds:
        if mode == "ro" and dest == src and (_covered(dest, system) or _covered(dest, ro_same)):
            continue
        out.append((dest, src, mode))
        if mode == "ro" and dest == src:
            ro_same.append(dest)
    return out


@dataclass
class SandboxCommand:
    """A ready-to-spawn child: argv + env, and what must be undone afterwards."""

    argv: list
    env: dict
    backend: str
    uid: Optional[int] = None         #: the uid the child runs as (None: parent's uid)
    limits: dict = field(default_factory=dict)  #: rlimits the child applies to itself
    cleanup: list = field(default_factory=list)  #: callables run after the child is gone

    def run_cleanup(self) -> None:
        while self.cleanup:
            fn = self.cleanup.pop()
            try:
                fn()
            except Exception:  # pragma: no cover - best effort
                log.debug("sandbox cleanup failed", exc_info=True)


def _uid_tasks(uid: int) -> int:
    """Tasks (threads) that currently run under ``uid`` (what RLIMIT_NPROC counts)."""
    n = 0
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/status") as f:
                    st = f.read()
                if f"\nUid:\t{uid}\t" in st:
                    n += int(st.split("\nThreads:\t", 1)[1].split("\n", 1)[0])
            except (OSError, IndexError, ValueError):
                continue
    return n


def child_rlimits(config: SandboxConfig, uid: Optional[int]) -> dict:
    """``config.rlimits()`` adjusted for who the child runs as (RLIMIT_NPROC is per uid)."""
    limits = config.rlimits()
    if uid is None:
        if is_root():
            limits["NPROC"] = None  # the kernel does not apply NPROC to root: do not pretend
        else:
            # the child shares our uid: allow `nproc` tasks more than the uid has now
            limits["NPROC"] = [_uid_tasks(os.getuid()) + config.nproc] * 2
    return limits


def _pick_uid(config: SandboxConfig, backend: str = "bwrap") -> Optional[int]:
    if config.sandbox_uid is None or not is_root() or backend == "none":
        return None
    if not (setpriv_drop_works() if backend == "bwrap" else unshare_works()):
        return None
    if config.sandbox_uid == "auto":
        return UID_BASE + ((os.getpid() << 6) + next(_uid_counter)) % UID_SPAN
    return int(config.sandbox_uid)


def build_command(child_args: list[str], policy_dir: Union[str, Path],
                  scratch_dir: Union[str, Path], config: SandboxConfig,
                  python: Optional[str] = None, backend: Optional[str] = None) -> SandboxCommand:
    """Command line + environment that run ``python child.py child_args...`` in the sandbox.

    ``policy_dir`` and ``scratch_dir`` must be absolute; the scratch dir is created (and, when
    the child runs under its own uid, chowned to that uid). ``child_args`` must refer to the
    policy dir by the same path: inside bwrap every host path is bound at its own path, so
    tracebacks show the paths the agent knows.
    """
    python = python or sys.executable
    backend = backend or resolve_backend(config.backend)
    if backend not in BACKENDS:
        raise ValueError(f"unknown sandbox backend {backend!r}")
    policy_dir = Path(policy_dir)
    scratch = Path(scratch_dir)
    scratch.mkdir(parents=True, exist_ok=True)
    env = child_env(scratch, config, python)
    uid = _pick_uid(config, backend)
    limits = child_rlimits(config, uid)
    py_argv = [python, "-B", "-s", "-P",  # -P: do not put the script's dir on sys.path
               str(CHILD_SCRIPT), *child_args,
               "--limits", json.dumps(limits, separators=(",", ":"))]
    cmd = SandboxCommand(argv=[], env=env, backend=backend, limits=limits)

    if backend == "none":
        cmd.argv = py_argv
        return cmd

    bind_policy = policy_dir
    if uid is not None:
        cmd.uid = uid
        os.chown(scratch, uid, uid)
        os.chmod(scratch, 0o700)
        if not _readable_by_others(policy_dir):
            staged = _stage_copy(policy_dir)
            bind_policy = staged
            cmd.cleanup.append(functools.partial(shutil.rmtree, staged.parent,
                                                 ignore_errors=True))
    binds = _bind_plan(python, policy_dir, bind_policy, scratch, config)

    if backend == "unshare":
        ops = unshare_ops(config.tmpfs_mb) + [[m, os.path.realpath(src), dest] for dest, src, m in binds]
        cmd.argv = unshare_argv(python, ops, str(scratch), uid, py_argv)
        return cmd

    cmd.argv = _bwrap_argv(binds, scratch, uid, py_argv, config.tmpfs_mb)
    return cmd


def _bwrap_argv(binds: list[tuple[str, str, str]], scratch: Path, uid: Optional[int],
                py_argv: list[str], tmpfs_mb: int) -> list[str]:
    """``bwrap ... -- [setpriv ... --] python child.py ...`` over the bind plan ``binds``."""
    argv = [shutil.which("bwrap") or "bwrap", *ns_args(), "--die-with-parent",
            "--as-pid-1", "--hostname", "clo-sandbox", *base_ro_args(),
            "--proc", "/proc", "--dev", "/dev",
            # private tmpfs; sized, because tmpfs pages are RAM outside RLIMIT_AS
            "--perms", "1777", "--size", str(tmpfs_mb * 1024 * 1024), "--tmpfs", "/tmp",
            "--perms", "1777", "--size", str(64 * 1024 * 1024), "--tmpfs", "/dev/shm"]
    mounted: list[str] = ["/usr", "/proc", "/dev"]
    made_dirs: set[str] = set()
    for dest, src, mode in binds:
        # bwrap creates missing mount points with mode 0700, which the unprivileged child
        # could not traverse: create every ancestor explicitly with 0755
        anc = []
        d = os.path.dirname(dest)
        while d not in ("/", "") and d not in made_dirs and not _covered(d, mounted):
            anc.append(d)
            d = os.path.dirname(d)
        for a in reversed(anc):
            if a == "/tmp":
                continue
            argv += ["--perms", "0755", "--dir", a]
            made_dirs.add(a)
        argv += ["--ro-bind" if mode == "ro" else "--bind", src, dest]
        mounted.append(dest)
    argv += ["--chdir", str(scratch)]
    if uid is not None:
        return argv + [*cap_args(), "--", *setpriv_args(shutil.which("setpriv"), uid), *py_argv]
    return argv + ["--", *py_argv]


def describe(config: SandboxConfig) -> dict:
    """What this machine gives for ``config`` (for run.json / logs)."""
    backend = resolve_backend(config.backend)
    iso = isolation(backend, config)
    return {"backend": backend, "available": available_backends(), "isolates": iso,
            "uid_drop": iso["uid"], "limits": config.rlimits()}

