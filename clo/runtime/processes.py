"""Host-side process helpers of the policy sandbox: the child's output drain, /proc walks, waits.

Nothing here reaps a child it only looks at: ``exited`` uses ``WNOWAIT``, so the child's pid (and
process group id) stay reserved until the owner reaps it after killing its tree.
"""
from __future__ import annotations

import fcntl
import logging
import os
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Optional

log = logging.getLogger(__name__)

STDERR_TAIL_BYTES = 4096
_F_SETPIPE_SZ = 1031


class StderrTail:
    """Drains the child's stderr (and stdout) so it never blocks; keeps the last bytes."""

    def __init__(self, fd: int, keep: int = STDERR_TAIL_BYTES, log_path: Optional[Path] = None,
                 log_limit: int = 1 << 20):
        self.fd = fd
        self.keep = keep
        self.buf = bytearray()
        self.total = 0
        self.lock = threading.Lock()
        self.log_path = log_path
        self.log_limit = log_limit
        self.thread = threading.Thread(target=self._run, name=f"clo-policy-stderr-{fd}",
                                       daemon=True)
        self.thread.start()

    def _run(self) -> None:
        logf = None
        logged = 0
        try:
            if self.log_path is not None:
                try:
                    logf = open(self.log_path, "ab")
                except OSError:
                    logf = None
            while True:
                try:
                    data = os.read(self.fd, 65536)
                except InterruptedError:
                    continue
                except OSError:
                    break
                if not data:
                    break
                with self.lock:
                    self.total += len(data)
                    self.buf += data
                    if len(self.buf) > 2 * self.keep:
                        del self.buf[:-self.keep]
                if logf is not None and logged < self.log_limit:
                    chunk = data[:self.log_limit - logged]
                    logf.write(chunk)
                    logf.flush()
                    logged += len(chunk)
        finally:
            if logf is not None:
                logf.close()
            try:
                os.close(self.fd)
            except OSError:
                pass

    def text(self) -> str:
        with self.lock:
            data = bytes(self.buf[-self.keep:])
            cut = self.total > len(data)
        out = data.decode("utf-8", "replace")
        return ("[...]\n" + out) if cut else out

    def join(self, timeout: float) -> None:
        self.thread.join(timeout)


def proc_children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        pass
    kids = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                if int(fields[1]) == pid:
                    kids.append(int(name))
            except (OSError, IndexError, ValueError):
                continue
    return kids


def descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for c in proc_children(p):
            if c not in out:
                out.append(c)
                todo.append(c)
    return out


def start_time(pid: int) -> Optional[int]:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[19])
    except (OSError, IndexError, ValueError):
        return None


def exited(pid: int) -> bool:
    """Has our child ``pid`` exited? Does not reap it (so its pid/pgid stay reserved)."""
    try:
        return os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
    except ChildProcessError:
        return True


def wait_exited(pid: int, timeout: float) -> bool:
    end = time.monotonic() + timeout
    delay = 0.0005
    while not exited(pid):
        if time.monotonic() >= end:
            return False
        time.sleep(delay)
        delay = min(delay * 2, 0.02)
    return True


def describe_status(rc: Optional[int]) -> str:
    if rc is None:
        return "still running"
    if rc < 0:
        try:
            name = signal.Signals(-rc).name
        except ValueError:
            name = f"signal {-rc}"
        return f"killed by {name}"
    if rc > 128 and rc - 128 < 65:
        try:
            return f"exit status {rc} ({signal.Signals(rc - 128).name}?)"
        except ValueError:
            pass
    return f"exit status {rc}"


class ChildPipes:
    """The child's three pipes (requests, replies, stderr) and the shared-memory reader fd."""

    def __init__(self):
        self.to_child_r, self.to_child_w = os.pipe()
        self.from_child_r, self.from_child_w = os.pipe()
        self.err_r, self.err_w = os.pipe()
        self.shm_ro: Optional[int] = None
        for fd in (self.to_child_w, self.from_child_w):
            try:
                fcntl.fcntl(fd, _F_SETPIPE_SZ, 1 << 20)
            except OSError:
                pass

    def child_fds(self) -> tuple[int, ...]:
        fds = (self.to_child_r, self.from_child_w)
        return fds + ((self.shm_ro,) if self.shm_ro is not None else ())

    def close_child_ends(self) -> None:
        """After the spawn: the child holds its ends, the parent closes them."""
        for fd in (self.to_child_r, self.from_child_w, self.err_w):
            os.close(fd)
        if self.shm_ro is not None:
            os.close(self.shm_ro)

    def close_all(self) -> None:
        for fd in (self.to_child_r, self.to_child_w, self.from_child_r, self.from_child_w,
                   self.err_r, self.err_w):
            os.close(fd)
        if self.shm_ro is not None:
            os.close(self.shm_ro)


def kill_sandbox(proc: subprocess.Popen, backend: Optional[str]) -> None:
    """SIGKILL the sandbox of child ``proc`` (its pid namespace, or its process group and, under
    ``none``, every descendant found), then reap it."""
    if proc.returncode is not None:
        return
    pid = proc.pid
    if not exited(pid):
        # Kill the sandbox's own pid 1 first (bwrap's init / unshare's child): the kernel
        # then kills every process of that pid namespace, including any that left the
        # process group, and the leader (our child) reaps it and exits by itself.
        victims = proc_children(pid)
        if backend == "none":
            victims = descendants(pid)  # best effort without a pid namespace
        for v in victims:
            try:
                os.kill(v, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        if victims:
            wait_exited(pid, 1.0)
    # The leader is not reaped yet, so its pid (= the pgid) cannot have been reused.
    try:
        os.killpg(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    try:
        proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:  # pragma: no cover - should not happen after SIGKILL
        log.warning("policy process %d did not die after SIGKILL", pid)
