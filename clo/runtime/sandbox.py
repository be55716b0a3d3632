"""How the policy child is launched: sandbox backend, command line, environment, limits.

Backends (``SandboxConfig.backend``; ``"auto"`` picks the first that works here). ``bwrap`` and
``unshare`` isolate the same things (network, filesystem, pids, and as root the uid); ``none``
isolates nothing but the environment and the limits:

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
``unshare`` the fallback where bubblewrap is not installed (util-linux only): ``unshare --mount
            --net --pid --ipc --uts --fork --kill-child --mount-proc`` (plus ``--user
            --map-root-user`` when the parent is not root), then the trusted step
            ``fsroot.py`` builds the same allow-listed root as bwrap (tmpfs root; read-only
            ``/usr``, loader files, Python prefixes, venv, ``clo/runtime``, policy dir; the
            scratch dir read-write; private ``/tmp`` and ``/dev/shm``; the namespace's
            ``/proc``; a ``/dev`` of null/zero/full/random/urandom/tty), detaches the host root
            (``pivot_root``), makes the root read-only, and execs ``setpriv``: as root it drops
            to a fresh unprivileged uid like bwrap (no capabilities, empty bounding set,
            ``no_new_privs``; NPROC enforced); in a user namespace it drops every capability
            and sets ``no_new_privs`` (the child keeps the parent's uid, which has no rights
            beyond it). No home directories, ``/root``, ``/etc``, run directories, other
            processes or network (not even loopback) are visible. The child is pid 1 of its
            namespace (killing it kills them all). Start-up costs ~0.07 s more than bwrap.
``none``    a plain subprocess (new session, cleared environment, rlimits). Warns.

Where neither ``bwrap`` nor ``unshare`` works, ``auto`` does not silently run code unsandboxed
when its origin is known to be untrusted: ``resolve_backend(requested, trusted_code=False)``
(LLM-written code, or a package scored by ``method=evaluate``) raises
:class:`SandboxUnavailable`, naming the probes' failures and the fix (``apt-get install
bubblewrap``); only an explicit ``none`` runs it. ``trusted_code=True`` (the embedded
``model=synth`` agent) runs under ``none`` with a warning. ``sandbox_for_run`` makes that
decision once per run, before anything is simulated, and gives run.json's
``{"requested", "backend", "isolates": {network, filesystem, pids, uid}}``.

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
import subprocess
import sys
import tempfile
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional, Union

log = logging.getLogger(__name__)

__all__ = [
    "SandboxConfig",
    "SandboxCommand",
    "BACKENDS",
    "available_backends",
    "bwrap_works",
    "unshare_works",
    "resolve_backend",
    "sandbox_for_run",
    "isolation",
    "SandboxUnavailable",
    "child_env",
    "build_command",
    "runtime_dir",
    "CHILD_SCRIPT",
]

BACKENDS = ("bwrap", "unshare", "none")
RUNTIME_DIR = Path(__file__).resolve().parent
CHILD_SCRIPT = RUNTIME_DIR / "child.py"
#: trusted first step inside ``unshare``: builds the private filesystem root
FSROOT_SCRIPT = RUNTIME_DIR / "fsroot.py"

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
    #: bwrap/unshare as root: uid/gid the child runs as; "auto" = a fresh uid per process, None = stay
    #: root (then NPROC is not enforced and rlimits could be raised by the policy).
    sandbox_uid: Union[int, str, None] = "auto"
    close_grace_s: float = 0.5      #: close(): time given to a clean exit before SIGKILL
    tmpfs_mb: int = 256             #: size of the sandbox's private /tmp (bwrap, unshare)
    max_message_mb: int = 256       #: largest message parent -> child (lazy images)
    max_reply_mb: int = 16          #: largest message child -> parent (actions, tracebacks)
    #: shared-memory segment (memfd, mapped read-only by the child) for large observation
    #: arrays; the pipe then carries only their headers. 0 = everything through the pipe.
    #: Only the pages written are allocated; the mapping counts toward the child's RLIMIT_AS.
    shm_mb: int = 64
    extra_ro_binds: tuple = ()      #: more host paths the policy may read (bwrap, unshare)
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


def _base_ops() -> list[list[str]]:
    """The system part of the sandbox root: ``/usr`` (+ the ``/bin``, ``/lib*`` links or dirs) and
    the few ``/etc`` files the dynamic loader needs, as ``[op, src_or_target, dest]``."""
    ops = [["ro", "/usr", "/usr"]]
    for top in ("/bin", "/sbin", "/lib", "/lib32", "/lib64", "/libx32"):
        if os.path.islink(top):
            ops.append(["symlink", os.readlink(top), top])
        elif os.path.isdir(top):
            ops.append(["ro", top, top])
    for f in ("/etc/ld.so.cache", "/etc/ld.so.conf", "/etc/ld.so.conf.d", "/etc/alternatives",
              "/etc/localtime", "/etc/nsswitch.conf", "/etc/mime.types"):
        if os.path.exists(f):
            ops.append(["ro", f, f])
    return ops


def _base_ro_args() -> list[str]:
    args: list[str] = []
    for op, a, b in _base_ops():
        args += ["--symlink" if op == "symlink" else "--ro-bind", a, b]
    return args


def _ns_args() -> list[str]:
    if _is_root():
        # privileged mode: no user namespace, so that the child can drop to a real other uid
        return ["--unshare-net", "--unshare-pid", "--unshare-ipc", "--unshare-uts",
                "--unshare-cgroup-try"]
    return ["--unshare-all"]


#: why a backend's probe failed (for the error that refuses to run without isolation)
_probe_errors: dict[str, str] = {}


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
        _probe_errors["bwrap"] = "not installed"
        return False
    ok, err = _run_probe([exe, *_ns_args(), "--die-with-parent", *_base_ro_args(),
                          "--proc", "/proc", "--dev", "/dev", "--", "/bin/true"])
    if not ok:
        _probe_errors["bwrap"] = f"installed but cannot create namespaces here: {err[-300:]}"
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
    """The ``unshare`` backend works here, filesystem isolation included (checked once):
    ``unshare --mount --net --pid`` (needs root, or user namespaces), the ``fsroot.py`` step
    builds a private root, and ``setpriv`` drops the child's uid (as root) / capabilities."""
    exe, sp = shutil.which("unshare"), shutil.which("setpriv")
    if not (exe and sp):
        _probe_errors["unshare"] = "util-linux `unshare` or `setpriv` not installed"
        return False
    ops = _unshare_ops(SandboxConfig())
    uid = _UID_BASE + _UID_SPAN if _is_root() else None  # a uid never handed to a sandbox
    ok, err = _run_probe(_unshare_argv(sys.executable, ops, "/", uid, ["/bin/true"]))
    if not ok:
        _probe_errors["unshare"] = f"cannot build a private mount namespace here: {err[-300:]}"
        log.info("unshare does not work here: %s", err)
    return ok


def _unshare_flags() -> list[str]:
    flags = ["--mount", "--net", "--pid", "--ipc", "--uts", "--fork", "--kill-child",
             "--mount-proc"]
    if not _is_root():
        flags[:0] = ["--user", "--map-root-user"]
    return flags


def _unshare_ops(config: "SandboxConfig") -> list[list]:
    """The system part of the ``unshare`` root (sources resolved here: inside, the host root
    is no longer the root, so absolute symlinks there would point nowhere): ``_base_ops``, the
    namespace's ``/proc``, a minimal ``/dev``, private size-capped ``/tmp`` and ``/dev/shm``
    (tmpfs pages are RAM outside RLIMIT_AS)."""
    base = [[op, a if op == "symlink" else os.path.realpath(a), b] for op, a, b in _base_ops()]
    return base + [["proc", "/proc"], ["dev", "/dev"],
            ["tmpfs", "/tmp", config.tmpfs_mb * 1024 * 1024, "1777"],
            ["tmpfs", "/dev/shm", 64 * 1024 * 1024, "1777"]]


def _unshare_argv(python: str, ops: list, chdir: str, uid: Optional[int],
                  tail: list[str]) -> list[str]:
    """``unshare ... -- python fsroot.py SPEC -- setpriv ... -- tail``."""
    sp = shutil.which("setpriv") or "/usr/bin/setpriv"
    if uid is not None:
        drop = _setpriv_args(sp, uid)[:-1]
    else:  # stay the same uid (0 of a user namespace, or root with sandbox_uid=None)
        drop = [sp, "--inh-caps=-all", "--bounding-set=-all"]
    spec = json.dumps({"ops": ops, "chdir": chdir}, separators=(",", ":"))
    return [shutil.which("unshare") or "unshare", *_unshare_flags(), "--",
            python, "-I", "-S", "-B", str(FSROOT_SCRIPT), spec, "--",
            *drop, "--no-new-privs", "--", *tail]


def available_backends() -> list[str]:
    """Backends that work on this machine, strongest first (``none`` always works)."""
    out = []
    if bwrap_works():
        out.append("bwrap")
    if unshare_works():
        out.append("unshare")
    out.append("none")
    return out


class SandboxUnavailable(RuntimeError):
    """No sandbox backend can isolate the filesystem here, and the code is not trusted."""


INSTALL_HINT = "apt-get install bubblewrap"
_warned_none: set = set()


def _warn_none(reason: str) -> None:
    if reason not in _warned_none:
        _warned_none.add(reason)
        warnings.warn(f"{reason}: policy code runs in a plain subprocess (rlimits and a cleared "
                      "environment only; network and filesystem NOT isolated: it can read and "
                      f"write your files). To sandbox it: {INSTALL_HINT}", RuntimeWarning,
                      stacklevel=3)


def no_isolation_message() -> str:
    why = "; ".join(f"{b}: {_probe_errors.get(b, 'does not work')}" for b in ("bwrap", "unshare"))
    return (f"no sandbox backend can isolate the filesystem on this machine ({why}), so code "
            "written by an LLM could read and write any of your files. Fix: install bubblewrap "
            f"(`{INSTALL_HINT}`; or let `unshare --mount --net --pid` work: run as root or enable "
            "unprivileged user namespaces). To run it without a sandbox anyway, at your own "
            "risk, ask for that explicitly with runtime.sandbox=none.")


def resolve_backend(requested: str = "auto", trusted_code: Optional[bool] = None) -> str:
    """The backend that runs policy code for ``requested`` (``auto`` = the strongest that works).

    Every backend but ``none`` isolates network, filesystem and pids. When neither works,
    ``auto`` depends on where the code comes from: ``trusted_code=False`` (an LLM wrote it, or
    it is a package from elsewhere) raises :class:`SandboxUnavailable` naming the problem and
    the fix; ``trusted_code=True`` (clo's own embedded agent, ``model=synth``) runs it under
    ``none`` with a warning; ``None`` (a library call that does not know) warns too.
    An explicit ``none`` always runs, with a warning. A named backend that does not work raises.
    """
    if requested == "auto":
        isolating = [b for b in available_backends() if b != "none"]
        if isolating:
            return isolating[0]
        if trusted_code is False:
            raise SandboxUnavailable(no_isolation_message())
        _warn_none("no sandbox backend (bwrap, unshare) works on this machine")
        return "none"
    if requested == "bwrap" and not bwrap_works():
        raise RuntimeError("sandbox backend 'bwrap' requested but bwrap "
                           f"{_probe_errors.get('bwrap', 'does not work here')} ({INSTALL_HINT})")
    if requested == "unshare" and not unshare_works():
        raise RuntimeError("sandbox backend 'unshare' requested but it does not work here: "
                           f"{_probe_errors.get('unshare', '')} (or use bwrap: {INSTALL_HINT})")
    if requested not in BACKENDS:
        raise ValueError(f"unknown sandbox backend {requested!r}")
    if requested == "none":
        _warn_none("sandbox backend 'none' requested (runtime.sandbox=none)")
    return requested


def isolation(backend: str, config: Optional["SandboxConfig"] = None) -> dict:
    """What ``backend`` isolates here: network, filesystem, pids (own namespace), uid (the
    child runs under an unprivileged uid of its own, not the parent's)."""
    config = config or SandboxConfig()
    if backend == "none":
        return {"network": False, "filesystem": False, "pids": False, "uid": False}
    uid = (config.sandbox_uid is not None and _is_root()
           and (setpriv_drop_works() if backend == "bwrap" else unshare_works()))
    return {"network": True, "filesystem": True, "pids": True, "uid": bool(uid)}


def sandbox_for_run(requested: str, trusted_code: bool,
                    config: Optional["SandboxConfig"] = None) -> dict:
    """Decide (once, before anything is simulated) the backend of a run; for run.json:
    ``{"requested", "backend", "isolates": {network, filesystem, pids, uid}}``.
    Raises :class:`SandboxUnavailable` for untrusted code on a machine that cannot isolate it."""
    backend = resolve_backend(requested, trusted_code=trusted_code)
    return {"requested": requested, "backend": backend,
            "isolates": isolation(backend, config)}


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


def _bind_plan(python: str, policy_dir: Path, bind_policy: Path, scratch: Path,
               config: SandboxConfig) -> list[tuple[str, str, str]]:
    """Host paths bound into the sandbox root (bwrap and unshare): ``(dest, src, "ro"|"rw")``,
    parents before children, without those already visible through ``/usr``, ``/etc`` or an
    enclosing read-only bind."""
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
        if _is_root():
            limits["NPROC"] = None  # the kernel does not apply NPROC to root: do not pretend
        else:
            # the child shares our uid: allow `nproc` tasks more than the uid has now
            limits["NPROC"] = [_uid_tasks(os.getuid()) + config.nproc] * 2
    return limits


def _pick_uid(config: SandboxConfig, backend: str = "bwrap") -> Optional[int]:
    if config.sandbox_uid is None or not _is_root() or backend == "none":
        return None
    if not (setpriv_drop_works() if backend == "bwrap" else unshare_works()):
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
    uid = _pick_uid(config, backend)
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
        ops = _unshare_ops(config) + [[m, os.path.realpath(src), dest] for dest, src, m in binds]
        cmd.argv = _unshare_argv(python, ops, str(scratch), uid, py_argv)
        return cmd

    argv = [shutil.which("bwrap") or "bwrap", *_ns_args(), "--die-with-parent",
            "--as-pid-1", "--hostname", "clo-sandbox", *_base_ro_args(),
            "--proc", "/proc", "--dev", "/dev",
            # private tmpfs; sized, because tmpfs pages are RAM outside RLIMIT_AS
            "--perms", "1777", "--size", str(config.tmpfs_mb * 1024 * 1024), "--tmpfs", "/tmp",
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
        argv += [*_cap_args(), "--", *_setpriv_args(shutil.which("setpriv"), uid), *py_argv]
    else:
        argv += ["--", *py_argv]
    cmd.argv = argv
    return cmd


def describe(config: SandboxConfig) -> dict:
    """What this machine gives for ``config`` (for run.json / logs)."""
    backend = resolve_backend(config.backend)
    iso = isolation(backend, config)
    return {"backend": backend, "available": available_backends(), "isolates": iso,
            "uid_drop": iso["uid"], "limits": config.rlimits()}

