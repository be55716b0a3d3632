"""Parent side of the sandboxed policy: spawn, talk to, time and kill the policy child.

One ``PolicyProcess`` = one sandboxed child running one ``Policy`` instance. The policy's
state persists across ``reset`` calls of the same process (the package contract says the
policy resets its internal state in ``reset``); the episode runner uses one process per
episode by default (fresh interpreter, fresh limits), which costs one start-up (~0.1 s with
bwrap here) per episode. ``RLIMIT_CPU`` covers the whole life of the process, the wall-clock
budget ``episode_timeout_s`` restarts at every ``reset``.

Not thread-safe: use one PolicyProcess from one thread. Create it in a thread that outlives it:
the sandbox is bound to its creating thread by ``PR_SET_PDEATHSIG`` (``bwrap
--die-with-parent`` / ``unshare --kill-child``) so that it dies with the parent.
"""
from __future__ import annotations

import atexit
import copy
import fcntl
import json
import logging
import os
import signal
import subprocess
import threading
import time
import weakref
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, NoReturn, Optional, Union

import numpy as np

from . import protocol
from .sandbox import SandboxCommand, SandboxConfig, build_command, resolve_backend

log = logging.getLogger(__name__)

__all__ = ["PolicyProcess", "PolicyError", "ERROR_KINDS", "STDERR_TAIL_BYTES"]

ERROR_KINDS = ("exception", "timeout", "crash", "bad_action", "protocol")
STDERR_TAIL_BYTES = 4096
_F_SETPIPE_SZ = 1031

Fetch = Callable[[str], Any]
_MISSING = object()


class PolicyError(Exception):
    """The policy failed; ends the episode as a failure, never the run.

    ``kind``: ``exception`` (raised in ``__init__``/``reset``/``act``, incl. MemoryError at the
    memory limit), ``timeout`` (step or episode budget; the process is killed), ``crash`` (the
    process died: segfault, ``os._exit``, CPU/memory kill; or it could not start),
    ``bad_action`` (not a finite float array of the action shape), ``protocol`` (the child sent
    something malformed; killed). ``message`` is one line for humans, ``traceback`` is the
    policy's traceback text (``exception``) or the tail of its stderr (other kinds).
    ``where`` is ``"__init__"``, ``"reset"`` or ``"act"``.
    """

    def __init__(self, kind: str, message: str, traceback: str = "", *,
                 where: Optional[str] = None, exc_type: Optional[str] = None,
                 stderr_tail: str = ""):
        if kind not in ERROR_KINDS:
            raise ValueError(f"unknown PolicyError kind {kind!r}")
        super().__init__(kind, message)
        self.kind = kind
        self.message = message
        self.traceback = traceback
        self.where = where
        self.exc_type = exc_type
        self.stderr_tail = stderr_tail

    def __str__(self) -> str:
        return f"[{self.kind}] {self.message}"

    def to_dict(self) -> dict:
        """JSON-able record for episode files / feedback."""
        return {"kind": self.kind, "message": self.message, "where": self.where,
                "exc_type": self.exc_type, "traceback": self.traceback,
                "stderr_tail": self.stderr_tail}


# ----------------------------------------------------------------------------------------------
# helpers


class _StderrTail:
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


def _proc_children(pid: int) -> list[int]:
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


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for c in _proc_children(p):
            if c not in out:
                out.append(c)
                todo.append(c)
    return out


def _start_time(pid: int) -> Optional[int]:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[19])
    except (OSError, IndexError, ValueError):
        return None


def _exited(pid: int) -> bool:
    """Has our child ``pid`` exited? Does not reap it (so its pid/pgid stay reserved)."""
    try:
        return os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
    except ChildProcessError:
        return True


def _wait_exited(pid: int, timeout: float) -> bool:
    end = time.monotonic() + timeout
    delay = 0.0005
    while not _exited(pid):
        if time.monotonic() >= end:
            return False
        time.sleep(delay)
        delay = min(delay * 2, 0.02)
    return True


def _describe_status(rc: Optional[int]) -> str:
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


def _coerce_array(name: str, value: np.ndarray) -> np.ndarray:
    dt = value.dtype
    if dt.kind == "b":
        return value
    if dt.kind == "u" and dt.itemsize == 1:
        return value
    if dt.kind in "iu":
        return value if dt in (np.int32, np.int64) and dt.isnative else value.astype(np.int64)
    if dt.kind == "f":
        if dt.itemsize <= 4:
            return value if dt == np.float32 and dt.isnative else value.astype(np.float32)
        return value if dt == np.float64 and dt.isnative else value.astype(np.float64)
    raise TypeError(f"observation field {name!r}: arrays of dtype {dt} cannot be sent to the "
                    "policy (allowed: bool, uint8, int32, int64, float32, float64)")


_live: "weakref.WeakSet[PolicyProcess]" = weakref.WeakSet()


@atexit.register
def _close_all() -> None:  # pragma: no cover - exercised at interpreter exit
    for pp in list(_live):
        try:
            pp.close()
        except Exception:
            pass


# ----------------------------------------------------------------------------------------------


class PolicyProcess:
    """A policy package running in its own sandboxed process.

    >>> with PolicyProcess(policy_dir, interface, scratch_dir, SandboxConfig()) as pp:
    ...     pp.reset(eager, lazy, absent, fetch)
    ...     action = pp.act(eager, lazy, absent, fetch)

    ``eager``: field -> ``np.ndarray`` (bool/uint8/int32/int64/float32/float64; other int and
    float dtypes are converted) or a JSON-able value (``step``, ``instruction``, ...).
    ``lazy``: names of fields produced on demand by ``fetch(name)`` (called at most once per
    field per call, only if the policy reads the field). ``absent``: removed field -> message
    the policy sees in ``ObservationFieldRemoved``.
    """

    def __init__(self, policy_dir: Union[str, Path], interface: Mapping[str, Any],
                 scratch_dir: Union[str, Path], config: Optional[SandboxConfig] = None, *,
                 action_dim: int = 12, python: Optional[str] = None,
                 stderr_log: Union[str, Path, None] = None):
        self.policy_dir = Path(policy_dir).resolve()
        self.scratch_dir = Path(scratch_dir).resolve()
        self.interface = dict(interface)
        self.config = config or SandboxConfig()
        self.action_dim = int(action_dim)
        self.python = python
        self.stderr_log = Path(stderr_log) if stderr_log is not None else None
        self.backend: Optional[str] = None
        self.startup_s: Optional[float] = None
        self.sandbox_uid: Optional[int] = None
        #: wall-clock time spent in the policy (excludes time in ``fetch``), this episode / all
        self.episode_policy_s = 0.0
        self.total_policy_s = 0.0
        self.total_fetch_s = 0.0
        self.calls = 0
        #: ``policy.phase`` after the last act() (the policy's own label, "" if it sets none)
        self.last_phase = ""
        #: field -> number of fetches during the last reset/act call, and over all calls
        self.last_fetches: dict[str, int] = {}
        self.fetch_counts: dict[str, int] = {}
        self._proc: Optional[subprocess.Popen] = None
        self._cmd: Optional[SandboxCommand] = None
        self._wfd: Optional[int] = None
        self._rfd: Optional[int] = None
        self._reader: Optional[protocol.FdReader] = None
        #: shared-memory segment for large observation arrays (None: everything via the pipe)
        self._shm: Optional[protocol.ShmWriter] = None
        #: bytes of observation arrays sent through shared memory
        self.shm_bytes = 0
        # what the child holds from earlier calls (constant fields are not re-sent): JSON eager
        # value per name (a private copy), the last lazy list and absent dict
        self._sent_json: dict[str, Any] = {}
        self._sent_lazy: Optional[list] = None
        self._sent_absent: Optional[dict] = None
        self._err: Optional[_StderrTail] = None
        self._owner_pid = os.getpid()
        self._call_id = 0
        self._started = False
        self._closed = False
        self._dead_reason: Optional[str] = None
        mib = 1024 * 1024
        self._max_out = self.config.max_message_mb * mib
        self._max_in = self.config.max_reply_mb * mib

    # -- life cycle ------------------------------------------------------------------------
    def __enter__(self) -> "PolicyProcess":
        if not self._started:
            self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            if not self._closed and self._started:
                self.close()
        except Exception:
            pass

    @property
    def pid(self) -> Optional[int]:
        """Host pid of the direct child (bwrap / unshare / python) = its process group id."""
        return self._proc.pid if self._proc is not None else None

    pgid = pid

    @property
    def alive(self) -> bool:
        return (self._proc is not None and not self._closed and self._dead_reason is None
                and not _exited(self._proc.pid))

    @property
    def stderr_tail(self) -> str:
        """The last ~4 KiB the policy wrote to stdout/stderr."""
        return self._err.text() if self._err is not None else ""

    def start(self) -> "PolicyProcess":
        """Spawn the sandboxed child and wait until ``Policy(interface)`` is built.

        Raises PolicyError (``exception`` if import or ``__init__`` raised, ``timeout`` past
        ``init_timeout_s``, ``crash`` if the child died or could not be started); the process
        is closed in all these cases.
        """
        if self._started:
            raise RuntimeError("PolicyProcess.start() called twice")
        self._started = True
        t0 = time.monotonic()
        try:
            json.dumps(self.interface)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"interface must be JSON-serialisable: {exc}") from None
        cfg = self.config
        self.backend = resolve_backend(cfg.backend)
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        err_r, err_w = os.pipe()
        for fd in (to_child_w, from_child_w):
            try:
                fcntl.fcntl(fd, _F_SETPIPE_SZ, 1 << 20)
            except OSError:
                pass
        args = ["--in-fd", str(to_child_r), "--out-fd", str(from_child_w),
                "--policy-dir", str(self.policy_dir), "--max-in-mb", str(cfg.max_message_mb),
                "--max-out-mb", str(cfg.max_reply_mb)]
        if self.backend == "none":
            args.append("--pdeathsig")
        pass_fds = [to_child_r, from_child_w]
        shm_ro = None
        if cfg.shm_mb > 0:
            try:
                self._shm = protocol.ShmWriter(cfg.shm_mb * 1024 * 1024)
                shm_ro = self._shm.reader_fd()
            except OSError as exc:  # no memfd here: everything goes through the pipe
                log.warning("no shared memory for observation arrays (%s); using the pipe", exc)
                if self._shm is not None:
                    self._shm.close()
                self._shm = None
            else:
                pass_fds.append(shm_ro)
                args += ["--shm-fd", str(shm_ro), "--shm-size", str(self._shm.size)]
        try:
            cmd = build_command(args, self.policy_dir, self.scratch_dir, cfg,
                                python=self.python, backend=self.backend)
            self._cmd = cmd
            self.sandbox_uid = cmd.uid
            self._proc = subprocess.Popen(
                cmd.argv, env=cmd.env, stdin=subprocess.DEVNULL, stdout=err_w, stderr=err_w,
                pass_fds=tuple(pass_fds), start_new_session=True,
                cwd=str(self.scratch_dir))
        except BaseException as exc:
            for fd in (to_child_r, to_child_w, from_child_r, from_child_w, err_r, err_w):
                os.close(fd)
            if shm_ro is not None:
                os.close(shm_ro)
            if self._shm is not None:
                self._shm.close()
                self._shm = None
            self._closed = True
            if self._cmd is not None:
                self._cmd.run_cleanup()
            if isinstance(exc, OSError):
                raise PolicyError("crash", f"could not start the policy process "
                                  f"({self.backend} backend): {exc}", where="__init__") from None
            raise
        os.close(to_child_r)
        os.close(from_child_w)
        os.close(err_w)
        if shm_ro is not None:
            os.close(shm_ro)
        self._wfd, self._rfd = to_child_w, from_child_r
        os.set_blocking(self._wfd, False)
        os.set_blocking(self._rfd, False)
        self._reader = protocol.FdReader(self._rfd, max_size=self._max_in)
        self._err = _StderrTail(err_r, log_path=self.stderr_log)
        _live.add(self)
        deadline = t0 + cfg.init_timeout_s
        try:
            self._send({"op": "init", "interface": self.interface}, None, deadline, "__init__")
            header, _ = self._recv(deadline, "__init__", budget="init_timeout_s")
        except PolicyError:
            self.close()
            raise
        if header.get("op") == "error":
            err = self._exception_error(header, "__init__")
            self.close()
            raise err
        if header.get("op") != "ready":
            self._fail("protocol", f"expected 'ready' from the policy process, got "
                       f"{str(header.get('op'))[:40]!r}", "__init__")
        self.startup_s = time.monotonic() - t0
        return self

    def close(self) -> None:
        """Stop the child: ask politely, then SIGKILL the sandbox (whole pid namespace /
        process group), reap it, close fds. Idempotent."""
        if self._closed:
            return
        self._closed = True
        _live.discard(self)
        proc = self._proc
        if os.getpid() != self._owner_pid:  # a forked copy of the parent: not ours to kill
            self._close_fds()
            return
        if proc is not None:
            # without a pid namespace, remember the descendants now: after a clean exit of the
            # child they would be re-parented and could no longer be found
            orphans = (_descendants(proc.pid) if self.backend == "none"
                       and not _exited(proc.pid) else [])
            starts = {p: _start_time(p) for p in orphans}
            if self._dead_reason is None and self._wfd is not None and not _exited(proc.pid):
                try:
                    protocol.send(self._wfd, {"op": "close"},
                                  deadline=time.monotonic() + 0.05)
                    _wait_exited(proc.pid, self.config.close_grace_s)
                except (protocol.ProtocolError, OSError):
                    pass
            self._kill_tree()
            for p, st in starts.items():
                if st is not None and _start_time(p) == st:  # still the same process
                    try:
                        os.kill(p, signal.SIGKILL)
                    except (ProcessLookupError, PermissionError):
                        pass
        self._close_fds()
        if self._shm is not None:
            self._shm.close()
            self._shm = None
        if self._err is not None:
            self._err.join(1.0)
        if self._cmd is not None:
            self._cmd.run_cleanup()

    def _close_fds(self) -> None:
        for name in ("_wfd", "_rfd"):
            fd = getattr(self, name)
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
                setattr(self, name, None)

    def _kill_tree(self) -> None:
        proc = self._proc
        if proc is None or proc.returncode is not None:
            return
        pid = proc.pid
        if not _exited(pid):
            # Kill the sandbox's own pid 1 first (bwrap's init / unshare's child): the kernel
            # then kills every process of that pid namespace, including any that left the
            # process group, and the leader (our child) reaps it and exits by itself.
            victims = _proc_children(pid)
            if self.backend == "none":
                victims = _descendants(pid)  # best effort without a pid namespace
            for v in victims:
                try:
                    os.kill(v, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
            if victims:
                _wait_exited(pid, 1.0)
        # The leader is not reaped yet, so its pid (= the pgid) cannot have been reused.
        try:
            os.killpg(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:  # pragma: no cover - should not happen after SIGKILL
            log.warning("policy process %d did not die after SIGKILL", pid)

    # -- errors ----------------------------------------------------------------------------
    def _fail(self, kind: str, message: str, where: str, traceback: str = "") -> NoReturn:
        """Kill the child and raise PolicyError(kind) with its stderr tail."""
        self._dead_reason = f"{kind}: {message}"
        rc = None
        if self._proc is not None:
            self._kill_tree()
            rc = self._proc.returncode
        if self._err is not None:
            self._err.join(0.5)
        tail = self.stderr_tail
        if kind == "crash":
            message = f"{message} ({_describe_status(rc)})"
            if "CPU time limit exceeded" in tail:
                message += f"; CPU time limit of {self.config.cpu_s} s exceeded"
            elif rc in (-signal.SIGKILL, 128 + signal.SIGKILL, 137):
                message += "; killed (memory or CPU limit?)"
        err = PolicyError(kind, message, traceback or tail, where=where, stderr_tail=tail)
        self.close()
        raise err

    def _exception_error(self, header: dict, where: str) -> PolicyError:
        where = str(header.get("where") or where)
        etype = str(header.get("exc_type") or "Exception")
        msg = str(header.get("message") or "")
        if where != "__init__":
            label = f"Policy.{where}()"
        elif header.get("phase") == "import":
            label = "loading policy.py"
        else:
            label = "Policy.__init__"
        text = f"{label} raised {etype}: {msg}" if msg else f"{label} raised {etype}"
        if etype == "MemoryError":
            text += f" (memory limit {self.config.memory_mb} MiB)"
        return PolicyError("exception", text, str(header.get("traceback") or ""), where=where,
                           exc_type=etype, stderr_tail=self.stderr_tail)

    def _check_usable(self, where: str) -> None:
        if not self._started:
            raise RuntimeError("PolicyProcess.start() was not called")
        if self._dead_reason is not None or self._closed:
            reason = self._dead_reason or "closed"
            raise PolicyError("crash", f"the policy process is not running ({reason})",
                              where=where, stderr_tail=self.stderr_tail)

    # -- channel ---------------------------------------------------------------------------
    def _send(self, header: dict, arrays: Optional[dict], deadline: float, where: str) -> None:
        try:
            protocol.send(self._wfd, header, arrays, max_size=self._max_out, deadline=deadline)
        except protocol.ChannelTimeout:
            self._fail("timeout", f"the policy process stopped reading its input during "
                       f"{where}", where)
        except protocol.ChannelClosed:
            _wait_exited(self._proc.pid, 0.5)
            self._fail("crash", f"the policy process died during {where}", where)

    def _recv(self, deadline: float, where: str, budget: str) -> tuple[dict, dict]:
        try:
            return self._reader.recv(deadline)
        except protocol.ChannelTimeout:
            limit = getattr(self.config, budget, None)
            what = {"step_timeout_s": f"{where} took longer than step_timeout_s={limit} s",
                    "episode_timeout_s": f"the policy used up its per-episode time budget "
                                         f"(episode_timeout_s={limit} s) during {where}",
                    "init_timeout_s": f"loading the policy took longer than "
                                      f"init_timeout_s={limit} s"}[budget]
            self._fail("timeout", what, where)
        except protocol.ChannelClosed:
            _wait_exited(self._proc.pid, 0.5)
            self._fail("crash", f"the policy process died during {where}", where)
        except protocol.ProtocolError as exc:
            self._fail("protocol", f"malformed message from the policy process: {exc}", where)

    # -- calls -----------------------------------------------------------------------------
    def reset(self, eager: Mapping[str, Any], lazy: Iterable[str] = (),
              absent: Optional[Mapping[str, str]] = None, fetch: Optional[Fetch] = None) -> None:
        """``Policy.reset(obs)``; also restarts the per-episode time budget."""
        self._check_usable("reset")
        self.episode_policy_s = 0.0
        self._call("reset", eager, lazy, absent, fetch)

    def act(self, eager: Mapping[str, Any], lazy: Iterable[str] = (),
            absent: Optional[Mapping[str, str]] = None,
            fetch: Optional[Fetch] = None) -> np.ndarray:
        """``Policy.act(obs)`` -> validated action: float64, shape (action_dim,), in [-1, 1]."""
        self._check_usable("act")
        header, arrays = self._call("act", eager, lazy, absent, fetch)
        self.last_phase = str(header.get("phase", ""))[:120]
        return self._validate_action(header, arrays)

    def _call(self, op: str, eager, lazy, absent, fetch) -> tuple[dict, dict]:
        cfg = self.config
        json_part: dict[str, Any] = {}
        arr_part: dict[str, np.ndarray] = {}
        big: dict[str, np.ndarray] = {}
        shm = self._shm
        for k, v in eager.items():
            if isinstance(v, np.ndarray):
                v = _coerce_array(k, v)
                if shm is not None and v.nbytes >= protocol.SHM_MIN_BYTES:
                    big[k] = v
                else:
                    arr_part[k] = v
            elif isinstance(v, np.generic):
                json_part[k] = v.item()
            else:
                json_part[k] = v
        lazy = [str(n) for n in lazy]
        absent = {str(k): str(v) for k, v in (absent or {}).items()}
        if lazy and fetch is None:
            raise ValueError("lazy fields given without a fetch callback")
        lazy_set = set(lazy)
        overlap = (lazy_set & set(eager)) | (set(absent) & (lazy_set | set(eager)))
        if overlap:
            raise ValueError(f"observation fields listed twice (eager/lazy/absent): "
                             f"{sorted(overlap)}")
        # JSON values equal to what the child already holds (instruction, geom table, camera
        # names, ...) are not sent again: the child reuses its frozen copy
        keep = []
        sent = self._sent_json
        for k in list(json_part):
            v = json_part[k]
            prev = sent.get(k, _MISSING)
            try:
                same = prev is not _MISSING and type(prev) is type(v) and bool(prev == v)
            except Exception:  # e.g. arrays inside a list: not JSON anyway, send() says so
                same = False
            if same:
                keep.append(k)
                del json_part[k]
        try:
            fresh = {k: copy.deepcopy(v) for k, v in json_part.items()
                     if not isinstance(v, (int, float, str, bool, type(None)))}
        except Exception:  # not copyable (the send will say why it is not JSON either)
            fresh = {}
        self._call_id += 1
        call_id = self._call_id
        header = {"op": op, "id": call_id, "eager": json_part}
        if keep:
            header["keep"] = keep
        if big:
            specs = shm.put(big)
            if specs is None:  # does not fit the segment: inline
                arr_part.update(big)
            else:
                header["shm"] = specs
                self.shm_bytes += sum(a.nbytes for a in big.values())
        if lazy and lazy == self._sent_lazy:
            header["keep_lazy"] = True
        elif lazy:
            header["lazy"] = lazy
        if absent and absent == self._sent_absent:
            header["keep_absent"] = True
        elif absent:
            header["absent"] = absent
        remaining_episode = cfg.episode_timeout_s - self.episode_policy_s
        if remaining_episode <= 0:
            self._fail("timeout", f"the policy used up its per-episode time budget "
                       f"(episode_timeout_s={cfg.episode_timeout_s} s)", op)
        if cfg.step_timeout_s <= remaining_episode:
            budget, limit = "step_timeout_s", cfg.step_timeout_s
        else:
            budget, limit = "episode_timeout_s", remaining_episode
        t0 = time.monotonic()
        deadline = t0 + limit
        fetch_s = 0.0
        fetched: dict[str, tuple[dict, Any]] = {}
        self.last_fetches = {}
        pending_exc: Optional[BaseException] = None
        self._send(header, arr_part, deadline, op)
        # the child has it now (a failed send kills the child, so both sides stay in step)
        for k, v in json_part.items():
            sent[k] = fresh.get(k, v)
        self._sent_lazy, self._sent_absent = lazy, absent
        while True:
            reply, arrays = self._recv(deadline, op, budget)
            rop = reply.get("op")
            if rop == "fetch" and reply.get("id") == call_id:
                name = reply.get("name")
                if not isinstance(name, str) or name not in lazy_set:
                    self._fail("protocol", f"the policy process asked for field "
                               f"{str(name)[:80]!r}, which is not a lazy field of this step", op)
                msg = fetched.get(name)
                if msg is None:
                    tf = time.monotonic()
                    try:
                        value = fetch(name)
                        if isinstance(value, np.ndarray):
                            msg = ({"op": "field", "name": name}, _coerce_array(name, value))
                        else:
                            if isinstance(value, np.generic):
                                value = value.item()
                            msg = ({"op": "field", "name": name, "value": value}, None)
                            json.dumps(value)
                    except Exception as exc:  # the parent's own error: tell the child, re-raise
                        pending_exc = pending_exc or exc
                        msg = ({"op": "fetch_error", "name": name,
                                "message": f"{type(exc).__name__}: {exc}"[:1000]}, None)
                    dt = time.monotonic() - tf
                    fetch_s += dt
                    deadline += dt  # rendering time is the simulator's, not the policy's
                    fetched[name] = msg
                    self.fetch_counts[name] = self.fetch_counts.get(name, 0) + 1
                self.last_fetches[name] = self.last_fetches.get(name, 0) + 1
                head, value = msg
                if value is None:
                    self._send(head, None, deadline, op)
                    continue
                if shm is not None and value.nbytes >= protocol.SHM_MIN_BYTES:
                    tf = time.monotonic()
                    specs = shm.put({"value": value})
                    dt = time.monotonic() - tf  # the copy into the segment is ours, too
                    fetch_s += dt
                    deadline += dt
                else:
                    specs = None
                if specs is None:
                    self._send(head, {"value": value}, deadline, op)
                else:
                    self.shm_bytes += value.nbytes
                    self._send(dict(head, shm=specs), None, deadline, op)
                continue
            if rop in ("done", "error") and reply.get("id") == call_id:
                break
            self._fail("protocol", f"unexpected message {str(rop)[:40]!r} from the policy "
                       f"process during {op}", op)
        elapsed = time.monotonic() - t0 - fetch_s
        self.episode_policy_s += elapsed
        self.total_policy_s += elapsed
        self.total_fetch_s += fetch_s
        self.calls += 1
        if pending_exc is not None:
            raise pending_exc
        if rop == "error":
            raise self._exception_error(reply, op)
        return reply, arrays

    def _validate_action(self, reply: dict, arrays: dict) -> np.ndarray:
        dim = self.action_dim
        want = f"a finite float array of shape ({dim},)"
        arr = arrays.get("action")
        if arr is None:
            what = str(reply.get("action_type") or "?")[:80]
            detail = reply.get("action_error")
            shown = str(reply.get("action_repr") or "")[:200]
            msg = f"act() must return {want}; it returned {what}"
            if detail:
                msg += f" ({str(detail)[:200]})"
            if shown:
                msg += f": {shown}"
            raise PolicyError("bad_action", msg, where="act", stderr_tail=self.stderr_tail)
        if arr.dtype.kind == "b":
            raise PolicyError("bad_action", f"act() must return {want}; it returned a bool "
                              "array", where="act", stderr_tail=self.stderr_tail)
        if arr.shape != (dim,):
            raise PolicyError("bad_action", f"act() must return {want}; it returned shape "
                              f"{tuple(arr.shape)}", where="act", stderr_tail=self.stderr_tail)
        action = arr.astype(np.float64)  # a fresh, writeable copy
        bad = ~np.isfinite(action)
        if bad.any():
            idx = np.flatnonzero(bad).tolist()
            raise PolicyError("bad_action", f"act() returned non-finite values "
                              f"{action[idx].tolist()} at indices {idx}", where="act",
                              stderr_tail=self.stderr_tail)
        np.clip(action, -1.0, 1.0, out=action)
        return action

    def __repr__(self) -> str:
        state = "closed" if self._closed else ("running" if self._started else "new")
        return (f"PolicyProcess({str(self.policy_dir)!r}, backend={self.backend}, "
                f"pid={self.pid}, {state})")
