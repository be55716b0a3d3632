"""Sandbox backends: which isolate what, which work on this machine, and which one runs a policy.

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
bubblewrap``; for a normal user whose kernel disables unprivileged user namespaces, which both
backends then need, the sysctl that does it: :func:`fix_hint`); only an explicit ``none`` runs it. ``trusted_code=True`` (the embedded
``model=synth`` agent) runs under ``none`` with a warning. ``sandbox_for_run`` makes that
decision once per run, before anything is simulated, and gives run.json's
``{"requested", "backend", "isolates": {network, filesystem, pids, uid}}``.
"""
from __future__ import annotations

import functools
import json
import logging
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Optional

from clo.errors import UserError

if TYPE_CHECKING:
    from clo.runtime.sandbox import SandboxConfig

log = logging.getLogger(__name__)

BACKENDS = ("bwrap", "unshare", "none")
#: trusted first step inside ``unshare``: builds the private filesystem root
FSROOT_SCRIPT = Path(__file__).resolve().parent / "fsroot.py"
#: size of the private /tmp of the probe sandbox (``SandboxConfig.tmpfs_mb``'s default)
TMPFS_MB = 256
#: uids handed to sandboxes: ``UID_BASE`` + [0, ``UID_SPAN``); ``UID_BASE + UID_SPAN`` is the probes'
UID_BASE = 200000
UID_SPAN = 60000
INSTALL_HINT = "apt-get install bubblewrap"
#: where the kernel's sysctls are read (a test points it elsewhere)
SYSCTL_DIR = Path("/proc/sys")
#: sysctls that stop a normal user from creating user namespaces: (name, value that blocks, fix)
USERNS_SYSCTLS = (("user.max_user_namespaces", "0", "15000"),
                  ("kernel.unprivileged_userns_clone", "0", "1"),        # Debian's older kernels
                  ("kernel.apparmor_restrict_unprivileged_userns", "1", "0"))  # Ubuntu 23.10+


def is_root() -> bool:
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


def base_ro_args() -> list[str]:
    args: list[str] = []
    for op, a, b in _base_ops():
        args += ["--symlink" if op == "symlink" else "--ro-bind", a, b]
    return args


def ns_args() -> list[str]:
    if is_root():
        # privileged mode: no user namespace, so that the child can drop to a real other uid
        return ["--unshare-net", "--unshare-pid", "--unshare-ipc", "--unshare-uts",
                "--unshare-cgroup-try"]
    return ["--unshare-all"]


def userns_blocked() -> Optional[tuple[str, str, str]]:
    """The sysctl ``(name, value, fix)`` that disables unprivileged user namespaces here, or None."""
    for name, off, fix in USERNS_SYSCTLS:
        try:
            value = (SYSCTL_DIR / name.replace(".", "/")).read_text().strip()
        except OSError:
            continue  # not this kernel's knob
        if value == off:
            return name, value, fix
    return None


def fix_hint() -> str:
    """How to get a working sandbox here: install bubblewrap, or (a normal user on a machine whose
    kernel disables unprivileged user namespaces, which both backends need then) the sysctl."""
    blocked = None if is_root() else userns_blocked()
    if blocked is None:
        return INSTALL_HINT
    name, value, fix = blocked
    return (f"unprivileged user namespaces are disabled on this machine ({name} = {value}), and as a "
            f"normal user both bwrap and unshare need them; an administrator can enable them (`sysctl -w "
            f"{name}={fix}`, kept across reboots in /etc/sysctl.d/) or make bubblewrap setuid root, which "
            f"works without them (`{INSTALL_HINT} && chmod u+s /usr/bin/bwrap`)")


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
    ok, err = _run_probe([exe, *ns_args(), "--die-with-parent", *base_ro_args(),
                          "--proc", "/proc", "--dev", "/dev", "--", "/bin/true"])
    if not ok:
        _probe_errors["bwrap"] = f"installed but cannot create namespaces here: {err[-300:]}"
        log.info("bwrap is installed but does not work here: %s", err)
    return ok


@functools.lru_cache(maxsize=None)
def setpriv_drop_works() -> bool:
    """bwrap (as root) + setpriv can switch the child to an unprivileged uid (checked once)."""
    exe, sp = shutil.which("bwrap"), shutil.which("setpriv")
    if not (exe and sp and is_root() and bwrap_works()):
        return False
    uid = str(UID_BASE + UID_SPAN)  # a uid never handed to a sandbox
    ok, err = _run_probe([exe, *ns_args(), "--die-with-parent", *base_ro_args(),
                          "--proc", "/proc", "--dev", "/dev", *cap_args(), "--",
                          *setpriv_args(sp, int(uid)), "/bin/true"])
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
    ops = unshare_ops(TMPFS_MB)
    uid = UID_BASE + UID_SPAN if is_root() else None  # a uid never handed to a sandbox
    ok, err = _run_probe(unshare_argv(sys.executable, ops, "/", uid, ["/bin/true"]))
    if not ok:
        _probe_errors["unshare"] = f"cannot build a private mount namespace here: {err[-300:]}"
        log.info("unshare does not work here: %s", err)
    return ok


def _unshare_flags() -> list[str]:
    flags = ["--mount", "--net", "--pid", "--ipc", "--uts", "--fork", "--kill-child",
             "--mount-proc"]
    if not is_root():
        flags[:0] = ["--user", "--map-root-user"]
    return flags


def unshare_ops(tmpfs_mb: int) -> list[list]:
    """The system part of the ``unshare`` root (sources resolved here: inside, the host root
    is no longer the root, so absolute symlinks there would point nowhere): ``_base_ops``, the
    namespace's ``/proc``, a minimal ``/dev``, private size-capped ``/tmp`` and ``/dev/shm``
    (tmpfs pages are RAM outside RLIMIT_AS)."""
    base = [[op, a if op == "symlink" else os.path.realpath(a), b] for op, a, b in _base_ops()]
    return base + [["proc", "/proc"], ["dev", "/dev"],
            ["tmpfs", "/tmp", tmpfs_mb * 1024 * 1024, "1777"],
            ["tmpfs", "/dev/shm", 64 * 1024 * 1024, "1777"]]


def unshare_argv(python: str, ops: list, chdir: str, uid: Optional[int],
                  tail: list[str]) -> list[str]:
    """``unshare ... -- python fsroot.py SPEC -- setpriv ... -- tail``."""
    sp = shutil.which("setpriv") or "/usr/bin/setpriv"
    if uid is not None:
        drop = setpriv_args(sp, uid)[:-1]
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


class SandboxUnavailable(UserError, RuntimeError):
    """No sandbox backend can isolate the filesystem here, and the code is not trusted."""


_warned_none: set = set()


def _warn_none(reason: str) -> None:
    if reason not in _warned_none:
        _warned_none.add(reason)
        warnings.warn(f"{reason}: policy code runs in a plain subprocess (rlimits and a cleared "
                      "environment only; network and filesystem NOT isolated: it can read and "
                      f"write your files). To sandbox it: {fix_hint()}", RuntimeWarning,
                      stacklevel=3)


def no_isolation_message() -> str:
    why = "; ".join(f"{b}: {_probe_errors.get(b, 'does not work')}" for b in ("bwrap", "unshare"))
    hint = fix_hint()
    fix = (f"install bubblewrap (`{INSTALL_HINT}`; or let `unshare --mount --net --pid` work: run as "
           "root or enable unprivileged user namespaces)") if hint == INSTALL_HINT else hint
    return (f"no sandbox backend can isolate the filesystem on this machine ({why}), so code "
            f"written by an LLM could read and write any of your files. Fix: {fix}. To run it "
            "without a sandbox anyway, at your own risk, ask for that explicitly with "
            "runtime.sandbox=none.")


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
        raise SandboxUnavailable("sandbox backend 'bwrap' requested but bwrap "
                                 f"{_probe_errors.get('bwrap', 'does not work here')} ({fix_hint()})")
    if requested == "unshare" and not unshare_works():
        hint = fix_hint()
        raise SandboxUnavailable("sandbox backend 'unshare' requested but it does not work here: "
                                 f"{_probe_errors.get('unshare', '')} "
                                 f"({'or use bwrap: ' + hint if hint == INSTALL_HINT else hint})")
    if requested not in BACKENDS:
        raise ValueError(f"unknown sandbox backend {requested!r}")
    if requested == "none":
        _warn_none("sandbox backend 'none' requested (runtime.sandbox=none)")
    return requested


def isolation(backend: str, config: Optional["SandboxConfig"] = None) -> dict:
    """What ``backend`` isolates here: network, filesystem, pids (own namespace), uid (the
    child runs under an unprivileged uid of its own, not the parent's)."""
    if backend == "none":
        return {"network": False, "filesystem": False, "pids": False, "uid": False}
    uid = ((config is None or config.sandbox_uid is not None) and is_root()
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


def cap_args() -> list[str]:
    return ["--cap-add", "CAP_SETUID", "--cap-add", "CAP_SETGID", "--cap-add", "CAP_SETPCAP"]


def setpriv_args(setpriv: str, uid: int) -> list[str]:
    return [setpriv, f"--reuid={uid}", f"--regid={uid}", "--clear-groups",
            "--inh-caps=-all", "--bounding-set=-all", "--"]
