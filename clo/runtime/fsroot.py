"""Trusted set-up step of the ``unshare`` sandbox backend: the sandbox's filesystem.

Run by :mod:`clo.runtime.sandbox` as the first program inside ``unshare --mount --net --pid
--fork --kill-child --mount-proc`` (plus ``--user --map-root-user`` when the parent is not root),
while it still holds the namespace's capabilities, and before any policy code exists::

    python -I -S -B .../clo/runtime/fsroot.py SPEC_JSON -- /usr/bin/setpriv ... -- python child.py ...

It builds the same view of the filesystem as the ``bwrap`` backend, by allow-list: a fresh
tmpfs root that holds only what ``SPEC_JSON`` names (read-only binds of ``/usr``, the Python
prefixes, the virtualenv, ``clo/runtime``, the policy dir; the scratch dir read-write; private
size-capped tmpfs ``/tmp`` and ``/dev/shm``; the namespace's own ``/proc``; a ``/dev`` with
null/zero/full/random/urandom/tty only). Everything else of the host (home directories,
``/root``, ``/etc``, run directories, the host's ``/tmp``) is simply not there. The host root is
then detached (``pivot_root`` + lazy unmount: no path leads back to it), the new root and
``/dev`` are made read-only, the working directory becomes the scratch dir, and the rest of the
command line is exec'd: ``setpriv`` drops to an unprivileged uid (as root) or drops every
capability (in a user namespace), sets ``no_new_privs``, and execs the policy child.

Stdlib only (imported before the host root goes away: nothing may be imported lazily after the
first pivot), never imports ``clo``; any failure exits with status 126 and one line on stderr
(``clo sandbox set-up failed: ...``), which the parent reports as a crash of the policy process.

SPEC_JSON: ``{"ops": [[op, *args], ...], "chdir": path}`` applied in order; ``op`` is one of
``ro``/``rw`` (src, dest: recursive bind; ``ro`` remounts every mount under dest read-only),
``symlink`` (target, dest), ``tmpfs`` (dest, size_bytes, octal mode), ``proc`` (dest),
``dev`` (dest).
"""
import ctypes
import json
import os
import sys

MS_RDONLY, MS_NOSUID, MS_NODEV, MS_NOEXEC = 1, 2, 4, 8
MS_REMOUNT, MS_NOATIME, MS_NODIRATIME, MS_BIND = 32, 1024, 2048, 4096
MS_REC, MS_PRIVATE, MS_RELATIME, MS_STRICTATIME = 16384, 1 << 18, 1 << 21, 1 << 24
MNT_DETACH = 2
_OPT_FLAGS = {"nosuid": MS_NOSUID, "nodev": MS_NODEV, "noexec": MS_NOEXEC, "noatime": MS_NOATIME,
              "nodiratime": MS_NODIRATIME, "relatime": MS_RELATIME}
#: pivot_root(2) has no libc wrapper: syscall numbers per architecture
_SYS_PIVOT_ROOT = {"x86_64": 155, "aarch64": 41, "arm64": 41, "riscv64": 41, "loongarch64": 41,
                   "i386": 217, "i686": 217, "s390x": 217, "ppc64le": 203, "ppc64": 203,
                   "armv7l": 218, "armv6l": 218}
DEV_NODES = ("null", "zero", "full", "random", "urandom", "tty")
OLD = "/oldroot"   # the host root, after the first pivot
NEW = "/newroot"   # the sandbox root being built

_libc = ctypes.CDLL(None, use_errno=True)
_libc.mount.argtypes = (ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_ulong,
                        ctypes.c_char_p)
_libc.umount2.argtypes = (ctypes.c_char_p, ctypes.c_int)


class SetupError(Exception):
    pass


def _b(s):
    return None if s is None else os.fsencode(s)


def _check(rc: int, what: str) -> None:
    if rc != 0:
        err = ctypes.get_errno()
        raise SetupError(f"{what}: {os.strerror(err)} (errno {err})")


def mount(src, dst, fstype, flags, data=None) -> None:
    _check(_libc.mount(_b(src), _b(dst), _b(fstype), flags, _b(data)),
           f"mount {src or fstype} on {dst}")


def umount(path: str) -> None:
    _check(_libc.umount2(_b(path), MNT_DETACH), f"umount {path}")


def pivot_root(new: str, old: str) -> None:
    nr = _SYS_PIVOT_ROOT.get(os.uname().machine)
    if nr is None:
        raise SetupError(f"pivot_root: unknown syscall number on {os.uname().machine}")
    _libc.syscall.restype = ctypes.c_long
    _check(_libc.syscall(ctypes.c_long(nr), _b(new), _b(old)), f"pivot_root {new}")


def _unescape(field: str) -> str:
    """Undo mountinfo's octal escapes (``\\040`` = space). No codec lookups: after the first
    pivot the stdlib is out of reach, so nothing may be imported lazily from here on."""
    out, i = bytearray(), 0
    raw = os.fsencode(field)
    while i < len(raw):
        if raw[i] == 0x5C and i + 3 < len(raw) and raw[i + 1:i + 4].isdigit():
            out.append(int(raw[i + 1:i + 4], 8) & 0xFF)
            i += 4
        else:
            out.append(raw[i])
            i += 1
    return os.fsdecode(bytes(out))


def _mounts_under(path: str):
    """(mount point, per-mount flags) of every mount at or below ``path`` (this root's view)."""
    out = []
    with open(OLD + "/proc/self/mountinfo") as f:
        for line in f:
            fields = line.split()
            point = _unescape(fields[4])
            if point == path or point.startswith(path.rstrip("/") + "/"):
                flags = 0
                for opt in fields[5].split(","):
                    flags |= _OPT_FLAGS.get(opt, 0)
                out.append((point, flags))
    return out


def _mountpoint(dest: str, is_dir: bool) -> None:
    if is_dir:
        os.makedirs(dest, mode=0o755, exist_ok=True)
    else:
        os.makedirs(os.path.dirname(dest), mode=0o755, exist_ok=True)
        if not os.path.exists(dest):
            os.close(os.open(dest, os.O_WRONLY | os.O_CREAT | os.O_CLOEXEC, 0o644))


def bind(src: str, dest: str, read_only: bool) -> None:
    host = OLD + src
    if not os.path.exists(host):
        raise SetupError(f"bind {src}: no such file or directory")
    target = NEW + dest
    _mountpoint(target, os.path.isdir(host))
    mount(host, target, None, MS_BIND | MS_REC)
    if read_only:  # the remount applies to one mount only: do every submount as well
        for point, flags in _mounts_under(target):
            mount(None, point, None, MS_REMOUNT | MS_BIND | MS_RDONLY | MS_NOSUID | MS_NODEV | flags)
    else:
        mount(None, target, None, MS_REMOUNT | MS_BIND | MS_NOSUID | MS_NODEV
              | dict(_mounts_under(target)).get(target, 0))


def tmpfs(dest: str, size: int, mode: str, flags: int = MS_NOSUID | MS_NODEV) -> None:
    target = NEW + dest
    _mountpoint(target, True)
    mount("tmpfs", target, "tmpfs", flags, f"mode={mode},size={int(size)}")


def proc(dest: str) -> None:
    target = NEW + dest
    _mountpoint(target, True)
    try:  # this pid namespace's own proc
        mount("proc", target, "proc", MS_NOSUID | MS_NODEV | MS_NOEXEC)
    except SetupError:  # (user namespaces may forbid a new proc mount): unshare's --mount-proc one
        mount(OLD + "/proc", target, None, MS_BIND | MS_REC)


def dev(dest: str) -> None:
    tmpfs(dest, 64 * 1024, "0755", MS_NOSUID | MS_NOEXEC)
    target = NEW + dest
    for name in DEV_NODES:
        if os.path.exists(f"{OLD}/dev/{name}"):
            _mountpoint(f"{target}/{name}", False)
            mount(f"{OLD}/dev/{name}", f"{target}/{name}", None, MS_BIND)
    for name, link in (("fd", "/proc/self/fd"), ("stdin", "/proc/self/fd/0"),
                       ("stdout", "/proc/self/fd/1"), ("stderr", "/proc/self/fd/2")):
        os.symlink(link, f"{target}/{name}")
    os.makedirs(f"{target}/shm", mode=0o755, exist_ok=True)


def setup(spec: dict) -> None:
    os.umask(0o022)
    mount(None, "/", None, MS_REC | MS_PRIVATE)
    # 1. a scratch tmpfs becomes the root; the host root stays reachable under /oldroot while
    #    the sandbox root is assembled in /newroot (bubblewrap does the same)
    base = "/tmp" if os.path.isdir("/tmp") else "/mnt"
    mount("tmpfs", base, "tmpfs", MS_NOSUID | MS_NODEV, "mode=0755,size=65536")
    os.mkdir(base + OLD, 0o755)
    os.mkdir(base + NEW, 0o755)
    pivot_root(base, base + OLD)
    os.chdir("/")
    mount("tmpfs", NEW, "tmpfs", MS_NOSUID | MS_NODEV, "mode=0755,size=1048576")
    ro_after = [(NEW, MS_NOSUID | MS_NODEV)]
    for op, *args in spec["ops"]:
        if op in ("ro", "rw"):
            bind(args[0], args[1], op == "ro")
        elif op == "symlink":
            os.makedirs(os.path.dirname(NEW + args[1]), mode=0o755, exist_ok=True)
            os.symlink(args[0], NEW + args[1])
        elif op == "tmpfs":
            tmpfs(args[0], args[1], args[2])
        elif op == "proc":
            proc(args[0])
        elif op == "dev":
            dev(args[0])
            ro_after.append((NEW + args[0], MS_NOSUID | MS_NOEXEC))
        else:
            raise SetupError(f"unknown op {op!r}")
    # 2. forget the host root, make the sandbox root the root, read-only
    umount(OLD)
    os.rmdir(OLD)
    for point, flags in ro_after:  # mounts made here: their flags are known
        mount(None, point, None, MS_REMOUNT | MS_BIND | MS_RDONLY | flags)
    os.chdir(NEW)
    pivot_root(".", ".")
    umount(".")      # the scratch tmpfs that was stacked on top
    os.chdir("/")
    os.chdir(spec["chdir"])


def main(argv: list) -> None:
    try:
        sep = argv.index("--")
        spec, cmd = json.loads(argv[0]), argv[sep + 1:]
        if sep != 1 or not cmd:
            raise SetupError("usage: fsroot.py SPEC_JSON -- COMMAND...")
        setup(spec)
        os.execv(cmd[0], cmd)
    except Exception as exc:  # noqa: BLE001 - any failure: refuse to start the policy
        sys.stderr.write(f"clo sandbox set-up failed: {exc}\n")
        sys.stderr.flush()
        os._exit(126)


if __name__ == "__main__":
    main(sys.argv[1:])
