"""Sandboxed host of one policy package (the untrusted side).

Run by :class:`clo.runtime.policy_process.PolicyProcess` inside the sandbox as::

    python -B -s -P .../clo/runtime/child.py --in-fd R --out-fd W --policy-dir DIR \
        [--limits JSON] [--max-in-mb N] [--max-out-mb N] [--pdeathsig] \
        [--shm-fd F --shm-size BYTES]

(``python -m clo.runtime.child ...`` works too.) It is run by path, not as ``clo.runtime.child``,
so that nothing of the ``clo`` package (simulator, configs, agents) is imported into the
sandbox: only this file and two stdlib+numpy modules loaded by path, ``protocol.py`` beside it
and ``clo/obs/observation.py``.

Order of events:
1. keep the channel fds private (close-on-exec, so the policy's subprocesses do not inherit
   them), point fd 1 at fd 2 (the policy's prints go to stderr, never into the channel) and
   fd 0 at /dev/null;
2. map the shared-memory segment read-only (``--shm-fd``; large observation arrays arrive
   there, the pipe carries their headers), then apply the resource limits to itself, before
   numpy or the policy are imported;
3. wait for ``init`` (the interface dict), put POLICY_DIR first on sys.path, import
   POLICY_DIR/policy.py as module ``policy`` and build ``Policy(interface)``; reply ``ready``
   or ``error``;
4. serve ``reset`` / ``act`` (each may send ``fetch`` requests for lazy fields and waits for
   the reply) and ``close``. Exceptions of the policy are sent back with their traceback and
   the child goes on serving; only a broken channel ends it.
"""
from __future__ import annotations

import os
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))
_TB_LIMIT = 32 * 1024
_MSG_LIMIT = 4 * 1024


def apply_rlimits(limits: dict) -> None:
    """``{"AS": [soft, hard], "CPU": ..., ...}`` -> setrlimit; a missing/None entry is skipped."""
    import resource
    for name, value in (limits or {}).items():
        if value is None:
            continue
        res = getattr(resource, "RLIMIT_" + name, None)
        if res is None:
            continue
        soft, hard = (int(v) for v in value)
        cur_soft, cur_hard = resource.getrlimit(res)
        if cur_hard != resource.RLIM_INFINITY and hard > cur_hard:
            hard = cur_hard  # cannot raise (unprivileged): keep the tighter one
        soft = min(soft, hard)
        try:
            resource.setrlimit(res, (soft, hard))
        except (ValueError, OSError) as exc:
            print(f"clo child: could not set RLIMIT_{name}={value}: {exc}", file=sys.stderr)


def _set_pdeathsig() -> None:
    try:
        import ctypes
        import signal
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
    except Exception:  # pragma: no cover - not Linux
        pass


#: the trusted modules the child loads by path (stdlib + numpy only), by short name
_SIBLINGS = {"protocol": ("runtime", "protocol"), "observation": ("obs", "observation")}


def _load_sibling(name: str):
    """Import protocol.py / ../obs/observation.py by path, without the clo package."""
    folder, stem = _SIBLINGS[name]
    pkg = __package__ or ""
    if pkg.endswith("runtime") and pkg in sys.modules:  # python -m clo.runtime.child
        import importlib
        return importlib.import_module(f"{pkg.rpartition('.')[0]}.{folder}.{stem}")
    import importlib.util
    modname = f"_clo_{folder}_{stem}"
    path = os.path.join(os.path.dirname(_HERE), folder, stem + ".py")
    spec = importlib.util.spec_from_file_location(modname, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[modname] = mod
    spec.loader.exec_module(mod)
    return mod


def _parse_args(argv: list[str]) -> dict:
    opts: dict = {"limits": None, "pdeathsig": False, "max_in_mb": 256, "max_out_mb": 16}
    it = iter(argv)
    for a in it:
        if a == "--in-fd":
            opts["in_fd"] = int(next(it))
        elif a == "--out-fd":
            opts["out_fd"] = int(next(it))
        elif a == "--policy-dir":
            opts["policy_dir"] = next(it)
        elif a == "--limits":
            import json
            opts["limits"] = json.loads(next(it))
        elif a == "--max-in-mb":
            opts["max_in_mb"] = int(next(it))
        elif a == "--max-out-mb":
            opts["max_out_mb"] = int(next(it))
        elif a == "--pdeathsig":
            opts["pdeathsig"] = True
        elif a == "--shm-fd":
            opts["shm_fd"] = int(next(it))
        elif a == "--shm-size":
            opts["shm_size"] = int(next(it))
        else:
            raise SystemExit(f"clo child: unknown argument {a!r}")
    for k in ("in_fd", "out_fd", "policy_dir"):
        if k not in opts:
            raise SystemExit(f"clo child: missing --{k.replace('_', '-')}")
    return opts


class _ChannelBroken(BaseException):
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
    this = os.path.abspath(__file__)

    def strip(t):
        while t is not None:
            frames = [f for f in t.stack if os.path.abspath(f.filename) != this]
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
            raise _ChannelBroken("parent closed the channel") from None
        except self.P.ProtocolError as exc:
            print(f"clo child: protocol error from parent: {exc}", file=sys.stderr)
            raise _ChannelBroken(str(exc)) from None

    def _shm_arrays(self, header: dict) -> dict:
        """Private copies of the arrays the parent put into shared memory for this message."""
        specs = header.get("shm")
        if not specs:
            return {}
        if self.shm is None:
            raise _ChannelBroken("shared-memory arrays sent but no segment is mapped")
        try:
            return self.shm.read(specs)
        except self.P.ProtocolError as exc:
            print(f"clo child: protocol error from parent: {exc}", file=sys.stderr)
            raise _ChannelBroken(str(exc)) from None

    def _send(self, header: dict, arrays: dict | None = None) -> None:
        try:
            self.P.send(self.wfd, header, arrays, max_size=self.max_out)
        except self.P.ChannelClosed:
            raise _ChannelBroken("parent closed the channel") from None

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
        except _ChannelBroken:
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
        raise _ChannelBroken("unexpected reply to fetch")

    def _eager(self, header: dict, arrays: dict) -> dict:
        """This call's eager fields; updates what is kept for later calls (see the parent)."""
        kept = self.kept
        eager = {}
        for k, v in (header.get("eager") or {}).items():
            eager[k] = kept[k] = self.O.freeze(v)
        for k in header.get("keep") or ():
            if type(k) is not str or k not in kept:
                print(f"clo child: parent kept unknown field {str(k)[:80]!r}", file=sys.stderr)
                raise _ChannelBroken("bad keep list")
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
        except _ChannelBroken:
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


def main(argv: list[str] | None = None) -> int:
    opts = _parse_args(sys.argv[1:] if argv is None else argv)
    rfd, wfd = opts["in_fd"], opts["out_fd"]
    # 1. channel privacy and stdio
    os.set_inheritable(rfd, False)
    os.set_inheritable(wfd, False)
    sys.stdout.flush()
    os.dup2(2, 1)
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.close(devnull)
    # 2. the shared segment (read-only), then the limits, before anything big is loaded
    shm = None
    if "shm_fd" in opts:
        import mmap
        fd = opts["shm_fd"]
        os.set_inheritable(fd, False)
        try:
            shm = mmap.mmap(fd, opts.get("shm_size", 0), flags=mmap.MAP_SHARED,
                            prot=mmap.PROT_READ)
        finally:
            os.close(fd)
    apply_rlimits(opts["limits"])
    if opts["pdeathsig"]:
        _set_pdeathsig()
    import signal
    cpu = (opts["limits"] or {}).get("CPU")

    def on_xcpu(signum, frame):  # soft RLIMIT_CPU reached
        os.write(2, f"\nclo child: CPU time limit exceeded (RLIMIT_CPU={cpu[0] if cpu else '?'}"
                    " s); exiting\n".encode())
        os._exit(152)
    signal.signal(signal.SIGXCPU, on_xcpu)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import faulthandler
    faulthandler.enable(file=sys.stderr)
    # drop our own directory from sys.path (run as a script without -P)
    for p in ("", _HERE):
        while p in sys.path:
            sys.path.remove(p)
    protocol = _load_sibling("protocol")
    observation = _load_sibling("observation")
    mib = 1024 * 1024
    server = Server(rfd, wfd, os.path.abspath(opts["policy_dir"]), protocol, observation,
                    max_in=opts["max_in_mb"] * mib, max_out=opts["max_out_mb"] * mib, shm=shm)
    try:
        return server.serve()
    except _ChannelBroken:
        return 0


if __name__ == "__main__":
    # flush/close quickly: skip interpreter teardown of the policy's objects
    code = main()
    try:
        sys.stderr.flush()
    finally:
        os._exit(code)
