"""Sandboxed host of one policy package (the untrusted side).

Run by :class:`clo.runtime.policy_process.PolicyProcess` inside the sandbox as::

    python -B -s -P .../clo/runtime/child.py --in-fd R --out-fd W --policy-dir DIR \
        [--limits JSON] [--max-in-mb N] [--max-out-mb N] [--pdeathsig] \
        [--shm-fd F --shm-size BYTES]

(``python -m clo.runtime.child ...`` works too.) It is run by path, not as ``clo.runtime.child``,
so that nothing of the ``clo`` package (simulator, configs, agents) is imported into the
sandbox: only this file and stdlib+numpy modules loaded by path (``_load_sibling``): the request
loop ``child_server.py`` and the codec ``protocol.py`` (with its parts ``protocol_*.py``) beside
it, as the stand-alone package ``_clo_runtime``, and ``clo/obs/observation.py``.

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


#: the trusted modules the child loads without the clo package (stdlib + numpy only), by short
#: name: (folder beside ``runtime``, module). ``protocol`` imports its parts (``protocol_codec``,
#: ``protocol_io``, ``protocol_shm``) relatively, from the same stand-alone package.
_SIBLINGS = {"protocol": ("runtime", "protocol"), "observation": ("obs", "observation"),
             "server": ("runtime", "child_server")}


def _load_sibling(name: str):
    """Import ``clo/<folder>/<module>.py`` by path, without the clo package.

    ``clo/<folder>`` becomes the stand-alone package ``_clo_<folder>`` (its ``__init__.py`` is
    not run), so that relative imports among these modules resolve to the files beside them,
    which the sandbox binds read-only with the whole ``clo/runtime`` directory."""
    folder, stem = _SIBLINGS[name]
    pkg = __package__ or ""
    import importlib
    if pkg.endswith("runtime") and pkg in sys.modules:  # python -m clo.runtime.child
        return importlib.import_module(f"{pkg.rpartition('.')[0]}.{folder}.{stem}")
    pkgname = f"_clo_{folder}"
    if pkgname not in sys.modules:
        import importlib.machinery
        import importlib.util
        spec = importlib.machinery.ModuleSpec(pkgname, None, is_package=True)
        spec.submodule_search_locations = [os.path.join(os.path.dirname(_HERE), folder)]
        sys.modules[pkgname] = importlib.util.module_from_spec(spec)
    return importlib.import_module(f"{pkgname}.{stem}")


def _json_arg(text: str):
    import json
    return json.loads(text)


#: option -> (key, type of its value); ``None``: a flag without a value
_OPTIONS = {"--in-fd": ("in_fd", int), "--out-fd": ("out_fd", int),
            "--policy-dir": ("policy_dir", str), "--limits": ("limits", _json_arg),
            "--max-in-mb": ("max_in_mb", int), "--max-out-mb": ("max_out_mb", int),
            "--pdeathsig": ("pdeathsig", None), "--shm-fd": ("shm_fd", int),
            "--shm-size": ("shm_size", int)}
_REQUIRED = ("in_fd", "out_fd", "policy_dir")


def _parse_args(argv: list[str]) -> dict:
    opts: dict = {"limits": None, "pdeathsig": False, "max_in_mb": 256, "max_out_mb": 16}
    it = iter(argv)
    for a in it:
        if a not in _OPTIONS:
            raise SystemExit(f"clo child: unknown argument {a!r}")
        key, convert = _OPTIONS[a]
        opts[key] = True if convert is None else convert(next(it))
    for k in _REQUIRED:
        if k not in opts:
            raise SystemExit(f"clo child: missing --{k.replace('_', '-')}")
    return opts


def _private_stdio(rfd: int, wfd: int) -> None:
    """Channel fds close-on-exec; fd 1 -> fd 2 (prints never reach the channel); fd 0 -> /dev/null."""
    os.set_inheritable(rfd, False)
    os.set_inheritable(wfd, False)
    sys.stdout.flush()
    os.dup2(2, 1)
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.close(devnull)


def _map_shm(opts: dict):
    """The shared segment mapped read-only (its descriptor closed), or None."""
    if "shm_fd" not in opts:
        return None
    import mmap
    fd = opts["shm_fd"]
    os.set_inheritable(fd, False)
    try:
        return mmap.mmap(fd, opts.get("shm_size", 0), flags=mmap.MAP_SHARED,
                         prot=mmap.PROT_READ)
    finally:
        os.close(fd)


def _install_handlers(limits: dict | None) -> None:
    """Exit with a message at the soft CPU limit, ignore SIGINT, dump tracebacks on faults."""
    import signal
    cpu = (limits or {}).get("CPU")

    def on_xcpu(signum, frame):  # soft RLIMIT_CPU reached
        os.write(2, f"\nclo child: CPU time limit exceeded (RLIMIT_CPU={cpu[0] if cpu else '?'}"
                    " s); exiting\n".encode())
        os._exit(152)
    signal.signal(signal.SIGXCPU, on_xcpu)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import faulthandler
    faulthandler.enable(file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    opts = _parse_args(sys.argv[1:] if argv is None else argv)
    rfd, wfd = opts["in_fd"], opts["out_fd"]
    # 1. channel privacy and stdio
    _private_stdio(rfd, wfd)
    # 2. the shared segment (read-only), then the limits, before anything big is loaded
    shm = _map_shm(opts)
    apply_rlimits(opts["limits"])
    if opts["pdeathsig"]:
        _set_pdeathsig()
    _install_handlers(opts["limits"])
    # drop our own directory from sys.path (run as a script without -P)
    for p in ("", _HERE):
        while p in sys.path:
            sys.path.remove(p)
    protocol = _load_sibling("protocol")
    observation = _load_sibling("observation")
    server_mod = _load_sibling("server")
    mib = 1024 * 1024
    server = server_mod.Server(rfd, wfd, os.path.abspath(opts["policy_dir"]), protocol,
                               observation, max_in=opts["max_in_mb"] * mib,
                               max_out=opts["max_out_mb"] * mib, shm=shm)
    try:
        return server.serve()
    except server_mod.ChannelBroken:
        return 0


if __name__ == "__main__":
    # flush/close quickly: skip interpreter teardown of the policy's objects
    code = main()
    try:
        sys.stderr.flush()
    finally:
        os._exit(code)
