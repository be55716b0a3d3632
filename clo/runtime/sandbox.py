"""How the policy child is launched: sandbox backend, command line, environment, limits.

Backends (``SandboxConfig.backend``; ``"auto"`` picks the first that works here):

``bwrap``   bubblewrap. New network, pid, ipc, uts (and cgroup) namespaces; the filesystem
            is an empty tmpfs root with read-only binds of ``/usr`` (+ the ``/bin``, ``/lib*``
            links), a few ``/etc`` files the dynamic loader needs, the Python prefix(es), the
            virtualenv, ``clo/runtime`` (the child code), the policy dir; the scratch dir is the
            only host directory bound read-write; private, size-capped tmpfs ``/tmp`` and
            ``/dev/shm`` (tmpfs pages are RAM outside RLIMIT_AS), ``/proc``, ``/dev``.
            No network at all (only a private loopback). ``--die-with-parent``;
            ``--as-pid-1``: the child is pid 1 of the namespace, so bwrap reaps it itself
            (with bwrap's extra init process the init would be left as a zombie for the
            host's init to reap) and killing it kills the whole namespace.
            When the parent runs as root, bwrap runs in privileged mode (no user namespace) and
            the child drops to an unprivileged, otherwise unused uid/gid (``setpriv``; all
            capabilities and the bounding set dropped, ``no_new_privs``), so that rlimits
            cannot be raised again and RLIMIT_NPROC is enforced (the kernel ignores NPROC for
            uid 0). When the parent is not root, bwrap's own user namespace is used.
``unshare`` util-linux ``unshare --net --pid --fork --kill-child --mount-proc``: no network,
            private pid namespace (the whole tree dies with its pid 1). No filesystem
            isolation, and as root the child could raise its rlimits again: a fallback only.
``none``    a plain subprocess (new session, cleared environment, rlimits). Warns.

Resource limits are applied by the trusted child code to itself *before* numpy or the policy
is imported (see ``child.apply_rlimits``), not via ``preexec_fn``: ``preexec_fn`` is unsafe in
a multi-threaded parent (the parent runs one stderr-drain thread per policy process, and the
episode runner may use threads) and it would add nothing, because a process may lower its own
limits at any time and only a privileged process can raise them, which is exactly the case
(root without bwrap) where preexec limits could be raised too.

RLIMIT_NPROC counts all processes *and threads* of a uid, system-wide. Under bwrap as root
each PolicyProcess gets its own uid (200000 + a per-process counter), so the limit is a
per-sandbox cap (default 64 tasks: the child itself, a few helper threads, and room for a
small worker pool) and concurrent sandboxes do not eat each other's quota. Under ``unshare``
and ``none`` as root the kernel does not enforce NPROC at all; what holds there is the pid
namespace (``unshare``: killing its pid 1 kills every process in it, including ones that
escaped the process group with setsid) and, for ``none``, killing the process group plus a
best-effort kill of all descendants found in /proc.
"""
from __future__ import annotations

import functools
import itertools
import json
import logging
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional, Union

log = logging.getLogger(__name__)

__all__ = [
    "SandboxConfig",
    "SandboxCommand",
    "BACKENDS",
    "available_backends",
    "bwrap_works",
    "unshare_works",
    "resolve_backend",
    "child_env",
    "build_command",
    "runtime_dir",
    "CHILD_SCRIPT",
]

BACKENDS = ("bwrap", "unshare", "none")
RUNTIME_DIR = Path(__file__).resolve().parent
CHILD_SCRIPT = RUNTIME_DIR / "child.py"

#: Environment variables that cap the thread pools of numeric libraries.
THREAD_CAPS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
               "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "BLIS_NUM_THREADS",
               "RAYON_NUM_THREADS", "TF_NUM_INTRAOP_THREADS", "TF_NUM_INTEROP_THREADS")

_UID_BASE = 200000
_UID_SPAN = 60000
_uid_counter = itertools.count()


def runtime_dir() -> Path:
    return RUNTIME_DIR


@dataclass
class SandboxConfig:
    """Knobs of the policy sandbox (all limits apply to one PolicyProcess)."""

    memory_mb: int = 4096           #: RLIMIT_AS (address space) of the child
    cpu_s: int = 600                #: RLIMIT_CPU of the child process (its whole lifetime)
    fsize_mb: int = 64              #: RLIMIT_FSIZE: largest file the child may write
    nproc: int = 64                 #: RLIMIT_NPROC (tasks of the sandbox uid), see module doc
    nofile: int = 256               #: RLIMIT_NOFILE
    step_timeout_s: float = 5.0     #: wall-clock limit of one reset()/act() call
    episode_timeout_s: float = 600.0  #: cumulative policy wall-clock per episode (reset..reset)
    init_timeout_s: float = 30.0    #: start-up: interpreter, imports, Policy(interface)
    backend: str = "auto"           #: "auto" | "bwrap" | "unshare" | "none"
    #: bwrap as root: uid/gid the child runs as; "auto" = a fresh uid per process, None = stay
    #: root (then NPROC is not enforced and rlimits could be raised by the policy).
    sandbox_uid: Union[int, str, None] = "auto"
    close_grace_s: float = 0.5      #: close(): time given to a clean exit before SIGKILL
    tmpfs_mb: int = 256             #: size of the sandbox's private /tmp (bwrap)
    max_message_mb: int = 256       #: largest message parent -> child (lazy images)
    max_reply_mb: int = 16          #: largest message child -> parent (actions, tracebacks)
    #: shared-memory segment (memfd, mapped read-only by the child) for large observation
    #: arrays; the pipe then carries only their headers. 0 = everything through the pipe.
    #: Only the pages written are allocated; the mapping counts toward the child's RLIMIT_AS.
    shm_mb: int = 64
    extra_ro_binds: tuple = ()      #: more host paths the policy may read (bwrap)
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


def _is_root() -> bool:
    return os.geteuid() == 0


def _base_ro_args() -> list[str]:
    args = ["--ro-bind", "/usr", "/usr"]
    for top in ("/bin", "/sbin", "/lib", "/lib32", "/lib64", "/libx32"):
        if os.path.islink(top):
            args += ["--symlink", os.readlink(top), top]
        elif os.path.isdir(top):
            args += ["--ro-bind", top, top]
    for f in ("/etc/ld.so.cache", "/etc/ld.so.conf", "/etc/ld.so.conf.d", "/etc/alternatives",
              "/etc/localtime", "/etc/nsswitch.conf", "/etc/mime.types"):
        if os.path.exists(f):
            args += ["--ro-bind", f, f]
    return args


def _ns_args() -> list[str]:
    if _is_root():
        # privileged mode: no user namespace, so that the child can drop to a real other uid
        return ["--unshare-net", "--unshare-pid", "--unshare-ipc", "--unshare-uts",
                "--unshare-cgroup-try"]
    return ["--unshare-all"]


def _run_probe(argv: list[str]) -> tuple[bool, str]:
    try:
        r = subprocess.run(argv, stdin=subprocess.DEVNULL, capture_output=True, timeout=20,
                           env={"PATH": "/usr/bin:/bin"})
    except (OSError, subprocess.SubprocessError) as exc:
        return False, str(exc)
    return r.returncode == 0, (r.stderr or b"").decode("utf-8", "replace").strip()


@functools.lru_cache(maxsize=None)
def bwrap_works() -> bool:
    """bwrap is installed and can create the namespaces we ask for (checked once)."""
    exe = shutil.which("bwrap")
    if not exe:
        return False
    ok, err = _run_probe([exe, *_ns_args(), "--die-with-parent", *_base_ro_args(),
                          "--proc", "/proc", "--dev", "/dev", "--", "/bin/true"])
    if not ok:
        log.info("bwrap is installed but does not work here: %s", err)
    return ok


@functools.lru_cache(maxsize=None)
def setpriv_drop_works() -> bool:
    """bwrap (as root) + setpriv can switch the child to an unprivileged uid (checked once)."""
    exe, sp = shutil.which("bwrap"), shutil.which("setpriv")
    if not (exe and sp and _is_root() and bwrap_works()):
        return False
    uid = str(_UID_BASE + _UID_SPAN)  # a uid never handed to a sandbox
    ok, err = _run_probe([exe, *_ns_args(), "--die-with-parent", *_base_ro_args(),
                          "--proc", "/proc", "--dev", "/dev", *_cap_args(), "--",
                          *_setpriv_args(sp, int(uid)), "/bin/true"])
    if not ok:
        log.info("setpriv uid drop inside bwrap does not work here: %s", err)
    return ok


@functools.lru_cache(maxsize=None)
def unshare_works() -> bool:
    """``unshare --net --pid --fork`` works here (needs root or user namespaces)."""
    exe = shutil.which("unshare")
    if not exe:
        return False
    ok, err = _run_probe([exe, *_unshare_flags(), "--", "/bin/true"])
    if not ok:
        log.info("unshare does not work here: %s", err)
    return ok


def _unshare_flags() -> list[str]:
    flags = ["--net", "--pid", "--fork", "--kill-child", "--mount-proc"]
    if not _is_root():
        flags.insert(0, "--map-root-user")
    return flags


def available_backends() -> list[str]:
    """Backends that work on this machine, strongest first (``none`` always works)."""
    out = []
    if bwrap_works():
        out.append("bwrap")
    if unshare_works():
        out.append("unshare")
    out.append("none")
    return out


_warned_none = False


def resolve_backend(requested: str = "auto") -> str:
    """Map ``auto`` to the strongest working backend; error if a named one does not work."""
    global _warned_none
    if requested == "auto":
        backend = available_backends()[0]
        if backend == "none" and not _warned_none:
            _warned_none = True
            warnings.warn("neither bwrap nor unshare works on this machine: policy code runs "
                          "in a plain subprocess (rlimits and a cleared environment only, "
                          "network and filesystem NOT isolated)", RuntimeWarning, stacklevel=3)
        return backend
    if requested == "bwrap" and not bwrap_works():
        raise RuntimeError("sandbox backend 'bwrap' requested but bwrap is not installed or "
                           "cannot create namespaces here (apt-get install bubblewrap)")
    if requested == "unshare" and not unshare_works():
        raise RuntimeError("sandbox backend 'unshare' requested but `unshare --net --pid` "
                           "does not work here")
    if requested not in BACKENDS:
        raise ValueError(f"unknown sandbox backend {requested!r}")
    return requested


# ----------------------------------------------------------------------------------------------
# command line


def _cap_args() -> list[str]:
    return ["--cap-add", "CAP_SETUID", "--cap-add", "CAP_SETGID", "--cap-add", "CAP_SETPCAP"]


def _setpriv_args(setpriv: str, uid: int) -> list[str]:
    return [setpriv, f"--reuid={uid}", f"--regid={uid}", "--clear-groups",
            "--inh-caps=-all", "--bounding-set=-all", "--"]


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
        if _is_root():
            limits["NPROC"] = None  # the kernel does not apply NPROC to root: do not pretend
        else:
            # the child shares our uid: allow `nproc` tasks more than the uid has now
            limits["NPROC"] = [_uid_tasks(os.getuid()) + config.nproc] * 2
    return limits


def _pick_uid(config: SandboxConfig) -> Optional[int]:
    if config.sandbox_uid is None or not _is_root() or not setpriv_drop_works():
        return None
    if config.sandbox_uid == "auto":
        return _UID_BASE + ((os.getpid() << 6) + next(_uid_counter)) % _UID_SPAN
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
    uid = _pick_uid(config) if backend == "bwrap" else None
    limits = child_rlimits(config, uid)
    py_argv = [python, "-B", "-s"]
    if sys.version_info >= (3, 11):
        py_argv.append("-P")  # do not put the script's dir on sys.path
    py_argv += [str(CHILD_SCRIPT), *child_args,
                "--limits", json.dumps(limits, separators=(",", ":"))]
    cmd = SandboxCommand(argv=[], env=env, backend=backend, limits=limits)

    if backend == "none":
        cmd.argv = py_argv
        return cmd
    if backend == "unshare":
        cmd.argv = [shutil.which("unshare") or "unshare", *_unshare_flags(), "--", *py_argv]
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

    argv = [shutil.which("bwrap") or "bwrap", *_ns_args(), "--die-with-parent",
            "--as-pid-1", "--hostname", "clo-sandbox", *_base_ro_args(),
            "--proc", "/proc", "--dev", "/dev",
            # private tmpfs; sized, because tmpfs pages are RAM outside RLIMIT_AS
            "--perms", "1777", "--size", str(config.tmpfs_mb * 1024 * 1024), "--tmpfs", "/tmp",
            "--perms", "1777", "--size", str(64 * 1024 * 1024), "--tmpfs", "/dev/shm"]
    # (dest, src, mode) binds; parents before children
    binds: list[tuple[str, str, str]] = []
    for p in _python_ro_paths(python):
        binds.append((p, p, "ro"))
    binds.append((str(RUNTIME_DIR), str(RUNTIME_DIR), "ro"))
    for p in config.extra_ro_binds:
        p = os.path.abspath(str(p))
        if os.path.exists(p):
            binds.append((p, p, "ro"))
    binds.append((str(policy_dir), str(bind_policy), "ro"))
    binds.append((str(scratch), str(scratch), "rw"))
    binds.sort(key=lambda b: (b[0].count("/"), b[0]))
    system = ["/usr", "/etc", "/proc", "/dev"]
    mounted: list[str] = ["/usr", "/proc", "/dev"]
    made_dirs: set[str] = set()
    ro_same: list[str] = []
    for dest, src, mode in binds:
        if mode == "ro" and dest == src and (_covered(dest, system) or _covered(dest, ro_same)):
            continue  # already visible through /usr or an enclosing read-only bind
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
        if mode == "ro" and dest == src:
            ro_same.append(dest)
    argv += ["--chdir", str(scratch)]
    if uid is not None:
        argv += [*_cap_args(), "--", *_setpriv_args(shutil.which("setpriv"), uid), *py_argv]
    else:
        argv += ["--", *py_argv]
    cmd.argv = argv
    return cmd


def describe(config: SandboxConfig) -> dict:
    """What this machine gives for ``config`` (for run.json / logs)."""
    backend = resolve_backend(config.backend)
    return {"backend": backend, "available": available_backends(),
            "uid_drop": backend == "bwrap" and _is_root() and config.sandbox_uid is not None
            and setpriv_drop_works(),
            "limits": config.rlimits()}

