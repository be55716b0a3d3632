"""The request loop of the sandboxed child (see ``child.py``): ``init``, ``reset`` / ``act`` with
their ``fetch`` requests, ``ping``, ``close``; errors of the policy are sent back with their
traceback (without the frames of the child's own files) and the loop goes on.

Only stdlib here; numpy is imported when the first action is sent. The protocol and observation
modules are passed in (``child.py`` loads them without the ``clo`` package), and so is this module.
"""
from __future__ import annotations

import os
import sys

_TB_LIMIT = 32 * 1024
_MSG_LIMIT = 4 * 1024
#: the child's own files: their frames are cut from the policy's tracebacks
_HOST_FILES = frozenset(os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), f))
                        for f in ("child.py", "child_server.py"))


class ChannelBroken(BaseException):
    """The parent went away or spoke nonsense; the child must exit (not for the policy)."""


def _truncate(text: str, limit: int) -> str:
    if len(text) <= limit:
        return text
    half = limit // 2
    return text[:half] + f"\n... [{len(text) - limit} characters cut] ...\n" + text[-half:]


def _format_exception(exc: BaseException) -> tuple[str, str, str]:
    """(type name, message, traceback text without this file's frames)."""
    import traceback
    te = traceback.TracebackException.from_exception(exc)

    def strip(t):
        while t is not None:
            frames = [f for f in t.stack if os.path.abspath(f.filename) not in _HOST_FILES]
            if frames:
                t.stack = traceback.StackSummary.from_list(frames)
            t = t.__cause__ or t.__context__
    strip(te)
    tb = "".join(te.format())
    try:
        msg = str(exc)
    except Exception:
        msg = "<unprintable exception>"
    return type(exc).__name__, _truncate(msg, _MSG_LIMIT), _truncate(tb, _TB_LIMIT)


class Server:
    def __init__(self, rfd: int, wfd: int, policy_dir: str, protocol, observation,
                 max_in: int, max_out: int, shm=None):
        self.rfd, self.wfd = rfd, wfd
        self.policy_dir = policy_dir
        self.P = protocol
        self.O = observation
        self.max_in, self.max_out = max_in, max_out
        self.reader = protocol.FdReader(rfd, max_size=max_in)
        self.shm = protocol.ShmReader(shm) if shm is not None else None
        # JSON eager fields, lazy names and removed fields sent by earlier calls: the parent
        # sends a value again only when it changed
        self.kept: dict = {}
        self.lazy: tuple = ()
        self.absent: dict = {}
        self.policy = None
        self.init_error: str | None = None

    # -- channel ---------------------------------------------------------------------------
    def _recv(self):
        try:
            return self.reader.recv()
        except self.P.ChannelClosed:
            raise ChannelBroken("parent closed the channel") from None
        except self.P.ProtocolError as exc:
            print(f"clo child: protocol error from parent: {exc}", file=sys.stderr)
            raise ChannelBroken(str(exc)) from None

    def _shm_arrays(self, header: dict) -> dict:
        """Private copies of the arrays the parent put into shared memory for this message."""
        specs = header.get("shm")
        if not specs:
            return {}
        if self.shm is None:
            raise ChannelBroken("shared-memory arrays sent but no segment is mapped")
        try:
            return self.shm.read(specs)
        except self.P.ProtocolError as exc:
            print(f"clo child: protocol error from parent: {exc}", file=sys.stderr)
            raise ChannelBroken(str(exc)) from None

    def _send(self, header: dict, arrays: dict | None = None) -> None:
        try:
            self.P.send(self.wfd, header, arrays, max_size=self.max_out)
        except self.P.ChannelClosed:
            raise ChannelBroken("parent closed the channel") from None

    def _send_error(self, call_id, where: str, exc: BaseException, phase: str = "") -> None:
        etype, msg, tb = _format_exception(exc)
        self._send({"op": "error", "id": call_id, "where": where, "phase": phase or where,
                    "exc_type": etype, "message": msg, "traceback": tb})

    # -- requests --------------------------------------------------------------------------
    def init(self, header: dict) -> None:
        import importlib.util
        interface = header.get("interface")
        phase = "import"
        try:
            path = os.path.join(self.policy_dir, "policy.py")
            if not os.path.isfile(path):
                raise FileNotFoundError(f"the policy package {self.policy_dir} has no policy.py")
            sys.path.insert(0, self.policy_dir)
            spec = importlib.util.spec_from_file_location("policy", path)
            mod = importlib.util.module_from_spec(spec)
            sys.modules["policy"] = mod
            spec.loader.exec_module(mod)
            cls = getattr(mod, "Policy", None)
            if cls is None:
                raise AttributeError("policy.py defines no `Policy` class")
            phase = "__init__"
            self.policy = cls(interface)
        except ChannelBroken:
            raise
        except BaseException as exc:  # noqa: BLE001 - report everything, SystemExit included
            self.init_error = f"{type(exc).__name__}: {exc}"
            self._send_error(None, "__init__", exc, phase=phase)
            return
        self._send({"op": "ready", "pid": os.getpid()})

    def _fetch(self, call_id, name: str):
        self._send({"op": "fetch", "id": call_id, "name": name})
        header, arrays = self._recv()
        op = header.get("op")
        if op == "field" and header.get("name") == name:
            if "shm" in header:
                arrays = self._shm_arrays(header)
            if "value" in arrays:
                return arrays["value"]
            return header.get("value")
        if op == "fetch_error" and header.get("name") == name:
            raise self.O.ObservationFetchError(
                f"the simulator could not produce observation field {name!r}: "
                f"{header.get('message', '')}")
        print(f"clo child: unexpected reply to fetch({name!r}): {str(header)[:200]}",
              file=sys.stderr)
        raise ChannelBroken("unexpected reply to fetch")

    def _eager(self, header: dict, arrays: dict) -> dict:
        """This call's eager fields; updates what is kept for later calls (see the parent)."""
        kept = self.kept
        eager = {}
        for k, v in (header.get("eager") or {}).items():
            eager[k] = kept[k] = self.O.freeze(v)
        for k in header.get("keep") or ():
            if type(k) is not str or k not in kept:
                print(f"clo child: parent kept unknown field {str(k)[:80]!r}", file=sys.stderr)
                raise ChannelBroken("bad keep list")
            eager[k] = kept[k]
        eager.update(arrays)
        if "shm" in header:
            eager.update(self._shm_arrays(header))
        if not header.get("keep_lazy"):
            self.lazy = tuple(header.get("lazy") or ())
        if not header.get("keep_absent"):
            self.absent = dict(header.get("absent") or {})
        return eager

    def call(self, op: str, header: dict, arrays: dict) -> None:
        call_id = header.get("id")
        eager = self._eager(header, arrays)  # always: keeps the kept fields in step
        if self.policy is None:
            self._send({"op": "error", "id": call_id, "where": op, "exc_type": "RuntimeError",
                        "message": f"Policy was not constructed ({self.init_error})",
                        "traceback": ""})
            return
        obs = self.O.Observation(eager, self.lazy, self.absent,
                                 fetch=lambda name: self._fetch(call_id, name))
        try:
            result = getattr(self.policy, op)(obs)
        except ChannelBroken:
            raise
        except BaseException as exc:  # noqa: BLE001
            obs._expire()
            self._send_error(call_id, op, exc)
            return
        obs._expire()
        if op == "reset":
            self._send({"op": "done", "id": call_id})
            return
        self._send_action(call_id, result)

    def _send_action(self, call_id, action) -> None:
        import numpy as np
        info = {"op": "done", "id": call_id, "action_type": type(action).__name__}
        try:  # the policy's own phase label, kept in the episode trace for feedback
            phase = getattr(self.policy, "phase", None)
            if phase is not None:
                info["phase"] = str(phase)[:120]
        except Exception:  # a hostile __getattr__ must not break the channel
            pass
        arr = None
        try:
            arr = np.asarray(action)
        except Exception as exc:  # ragged lists etc.
            info["action_error"] = f"cannot convert to an array: {exc}"[:500]
        if arr is not None and arr.dtype.kind not in "biuf":
            info["action_error"] = f"array of dtype {arr.dtype}"
            arr = None
        if arr is not None:
            if arr.dtype.kind == "f" and arr.dtype.itemsize < 4:
                arr = arr.astype(np.float32)
            elif arr.dtype.kind == "f" and arr.dtype.itemsize > 8:
                arr = arr.astype(np.float64)
            elif arr.dtype.kind in "iu" and arr.dtype not in (np.uint8, np.int32, np.int64):
                arr = arr.astype(np.int64)
            if arr.size > 4096:
                info["action_error"] = f"array of shape {arr.shape} is far too large"
                info["action_shape"] = list(arr.shape)
                arr = None
        if arr is None:
            try:
                info["action_repr"] = repr(action)[:300]
            except Exception:
                info["action_repr"] = "<unprintable>"
            self._send(info)
        else:
            self._send(info, {"action": arr})

    def serve(self) -> int:
        while True:
            header, arrays = self._recv()
            op = header.get("op")
            if op == "init":
                self.init(header)
            elif op in ("reset", "act"):
                self.call(op, header, arrays)
            elif op == "ping":
                self._send({"op": "pong", "id": header.get("id")})
            elif op == "close":
                return 0
            else:
                print(f"clo child: unknown request {str(op)[:50]!r}", file=sys.stderr)
                return 3
