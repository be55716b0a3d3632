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
import json
import logging
import os
import signal
import subprocess
import time
import weakref
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, NoReturn, Optional, Union

import numpy as np

import clo.runtime.protocol as protocol
from clo.runtime.backends import resolve_backend
from clo.runtime.policy_error import PolicyError, exception_error, validated_action
from clo.runtime.policy_calls import PolicyCalls
from clo.runtime.policy_messages import MessageEncoder
from clo.runtime.processes import (ChildPipes, StderrTail, describe_status, descendants, exited,
                                   kill_sandbox, start_time, wait_exited)
from clo.runtime.sandbox import SandboxCommand, SandboxConfig, build_command

log = logging.getLogger(__name__)

__all__ = ["PolicyProcess"]

Fetch = Callable[[str], Any]


_live: "weakref.WeakSet[PolicyProcess]" = weakref.WeakSet()


@atexit.register
def _close_all() -> None:  # pragma: no cover - exercised at interpreter exit
    for pp in list(_live):
        try:
            pp.close()
        except Exception:
            pass


class PolicyProcess(PolicyCalls):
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
        #: builds each call's request; knows what the child holds from earlier calls
        self._messages = MessageEncoder()
        self._err: Optional[StderrTail] = None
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
                and not exited(self._proc.pid))

    @property
    def shm_bytes(self) -> int:
        """Bytes of observation arrays sent through shared memory."""
        return self._messages.shm_bytes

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
        self.backend = resolve_backend(self.config.backend)
        pipes = ChildPipes()
        args = ["--in-fd", str(pipes.to_child_r), "--out-fd", str(pipes.from_child_w),
                "--policy-dir", str(self.policy_dir), "--max-in-mb", str(self.config.max_message_mb),
                "--max-out-mb", str(self.config.max_reply_mb)]
        if self.backend == "none":
            args.append("--pdeathsig")
        args += self._open_shm(pipes)
        self._spawn(args, pipes)
        self._wfd, self._rfd = pipes.to_child_w, pipes.from_child_r
        os.set_blocking(self._wfd, False)
        os.set_blocking(self._rfd, False)
        self._reader = protocol.FdReader(self._rfd, max_size=self._max_in)
        self._err = StderrTail(pipes.err_r, log_path=self.stderr_log)
        _live.add(self)
        self._handshake(t0 + self.config.init_timeout_s)
        self.startup_s = time.monotonic() - t0
        return self

    def _open_shm(self, pipes: ChildPipes) -> list[str]:
        """The shared-memory segment for large observation arrays, if this machine has memfd;
        the child's arguments that name it."""
        if self.config.shm_mb <= 0:
            return []
        try:
            self._shm = protocol.ShmWriter(self.config.shm_mb * 1024 * 1024)
            pipes.shm_ro = self._shm.reader_fd()
        except OSError as exc:  # no memfd here: everything goes through the pipe
            log.warning("no shared memory for observation arrays (%s); using the pipe", exc)
            if self._shm is not None:
                self._shm.close()
            self._shm = None
            return []
        self._messages.shm = self._shm
        return ["--shm-fd", str(pipes.shm_ro), "--shm-size", str(self._shm.size)]

    def _spawn(self, args: list[str], pipes: ChildPipes) -> None:
        """Start the sandboxed child; on failure close everything (``crash`` for an OSError)."""
        try:
            cmd = build_command(args, self.policy_dir, self.scratch_dir, self.config,
                                python=self.python, backend=self.backend)
            self._cmd = cmd
            self.sandbox_uid = cmd.uid
            self._proc = subprocess.Popen(
                cmd.argv, env=cmd.env, stdin=subprocess.DEVNULL, stdout=pipes.err_w,
                stderr=pipes.err_w, pass_fds=pipes.child_fds(), start_new_session=True,
                cwd=str(self.scratch_dir))
        except BaseException as exc:
            pipes.close_all()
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
        pipes.close_child_ends()

    def _handshake(self, deadline: float) -> None:
        """Send ``init`` (the interface) and wait for ``ready``."""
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
            orphans = (descendants(proc.pid) if self.backend == "none"
                       and not exited(proc.pid) else [])
            starts = {p: start_time(p) for p in orphans}
            if self._dead_reason is None and self._wfd is not None and not exited(proc.pid):
                try:
                    protocol.send(self._wfd, {"op": "close"},
                                  deadline=time.monotonic() + 0.05)
                    wait_exited(proc.pid, self.config.close_grace_s)
                except (protocol.ProtocolError, OSError):
                    pass
            self._kill_tree()
            for p, st in starts.items():
                if st is not None and start_time(p) == st:  # still the same process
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
        if self._proc is not None:
            kill_sandbox(self._proc, self.backend)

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
            message = f"{message} ({describe_status(rc)})"
            if "CPU time limit exceeded" in tail:
                message += f"; CPU time limit of {self.config.cpu_s} s exceeded"
            elif rc in (-signal.SIGKILL, 128 + signal.SIGKILL, 137):
                message += "; killed (memory or CPU limit?)"
        err = PolicyError(kind, message, traceback or tail, where=where, stderr_tail=tail)
        self.close()
        raise err

    def _exception_error(self, header: dict, where: str) -> PolicyError:
        return exception_error(header, where, self.config.memory_mb, self.stderr_tail)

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
            wait_exited(self._proc.pid, 0.5)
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
            wait_exited(self._proc.pid, 0.5)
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
        return validated_action(header, arrays, self.action_dim, self.stderr_tail)

    def __repr__(self) -> str:
        state = "closed" if self._closed else ("running" if self._started else "new")
        return (f"PolicyProcess({str(self.policy_dir)!r}, backend={self.backend}, "
                f"pid={self.pid}, {state})")
