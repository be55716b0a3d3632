"""Tests of what sandboxed policy code cannot reach or exceed: environment, network,
filesystem, host files, rlimits, forged messages. Fast."""
from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from clo.runtime import backends as sb
from clo.runtime.policy_error import PolicyError
from clo.runtime.policy_process import PolicyProcess
from clo.runtime.sandbox import RUNTIME_DIR, SandboxConfig
from runtime_helpers import (BACKENDS, CONST, ISOLATING_PARAMS, STATE,
                             group_gone, open_pp)


@pytest.mark.parametrize("backend", BACKENDS)
def test_environment_is_cleared(tmp_path, backend, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test-should-not-leak")
    monkeypatch.setenv("ANTHROPIC_API_KEY", "sk-ant-should-not-leak")
    assert os.environ["OPENAI_API_KEY"]
    src = """
    import os, json, numpy as np
    class Policy:
        def __init__(self, interface):
            with open(os.path.join(os.environ["HOME"], "env.json"), "w") as f:
                json.dump(dict(os.environ), f)
        def reset(self, obs): pass
        def act(self, obs): return np.zeros(12)
    """
    with open_pp(tmp_path, src, backend) as pp:
        pp.act(STATE)
    env = json.loads((tmp_path / "scratch" / "env.json").read_text())
    assert "OPENAI_API_KEY" not in env and "ANTHROPIC_API_KEY" not in env
    assert not any("sk-" in v for v in env.values())
    assert env["HOME"] == env["TMPDIR"] == str((tmp_path / "scratch").resolve())
    assert env["PYTHONHASHSEED"] == "0" and env["OMP_NUM_THREADS"] == "1"
    assert env["OPENBLAS_NUM_THREADS"] == "1"


@pytest.mark.parametrize("backend", ISOLATING_PARAMS)
def test_no_network(tmp_path, backend):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    port = server.getsockname()[1]
    socket.create_connection(("127.0.0.1", port), timeout=2).close()  # reachable from here
    src = f"""
    import socket, numpy as np
    class Policy:
        def __init__(self, interface):
            self.results = []
            for addr in [("127.0.0.1", {port}), ("1.1.1.1", 80)]:
                try:
                    socket.create_connection(addr, timeout=1).close()
                    self.results.append(1.0)
                except OSError as e:
                    print("connect", addr, "failed:", e)
                    self.results.append(-1.0)
        def reset(self, obs): pass
        def act(self, obs): return np.array(self.results + [0.0] * 10)
    """
    try:
        with open_pp(tmp_path, src, backend) as pp:
            a = pp.act(STATE)
    finally:
        server.close()
    assert a[0] == -1.0 and a[1] == -1.0


@pytest.mark.parametrize("backend", ISOLATING_PARAMS)
def test_filesystem_is_read_only_outside_scratch(tmp_path, backend):
    outside = tmp_path / "outside.txt"
    src = f"""
    import os, numpy as np
    TARGETS = [{str(outside)!r}, os.path.join(os.path.dirname(__file__), "evil.py"),
               "/work_evil.txt", {str(Path(RUNTIME_DIR) / "evil.py")!r},
               os.path.expanduser("~/ok.txt"), "/tmp/private_tmp_ok.txt"]
    class Policy:
        def __init__(self, interface):
            self.res = []
            for t in TARGETS:
                try:
                    with open(t, "w") as f:
                        f.write("x")
                    self.res.append(1.0)
                except OSError:
                    self.res.append(-1.0)
            try:                                   # /tmp is a small private tmpfs
                with open("/tmp/big", "wb") as f:
                    for _ in range(16):
                        f.write(b"x" * 1024 * 1024)
                self.res.append(1.0)
            except OSError:
                self.res.append(-1.0)
            with open("/dev/shm/x", "w") as f:     # POSIX shm works
                f.write("x")
        def reset(self, obs): pass
        def act(self, obs): return np.array(self.res + [0.0] * (12 - len(self.res)))
    """
    with open_pp(tmp_path, src, backend, tmpfs_mb=8) as pp:
        a = pp.act(STATE)
    assert list(a[:7]) == [-1.0, -1.0, -1.0, -1.0, 1.0, 1.0, -1.0]
    assert not outside.exists() and not (tmp_path / "policy" / "evil.py").exists()
    assert (tmp_path / "scratch" / "ok.txt").read_text() == "x"
    assert not Path("/tmp/private_tmp_ok.txt").exists()   # the sandbox's /tmp is private


@pytest.mark.parametrize("backend", ISOLATING_PARAMS)
def test_host_files_are_not_visible(tmp_path, backend):
    secret = tmp_path / "secret_dir"
    secret.mkdir()
    (secret / "key.txt").write_text("s3cret")
    src = f"""
    import os, numpy as np
    class Policy:
        def __init__(self, interface):
            self.v = [1.0 if os.path.exists(p) else -1.0 for p in
                      [{str(secret / "key.txt")!r}, "/etc/shadow", "/work/main/pyproject.toml",
                       "/work/main/clo/sim", "/root/.bash_history"]]
        def reset(self, obs): pass
        def act(self, obs): return np.array(self.v + [0.0] * 7)
    """
    with open_pp(tmp_path, src, backend) as pp:
        np.testing.assert_array_equal(pp.act(STATE)[:5], -1.0)


def test_memory_limit(tmp_path):
    src = """
    import numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            big = np.zeros(8 * 1024 ** 3, dtype=np.uint8)     # 8 GiB
            return np.zeros(12) + big[0]
    """
    with open_pp(tmp_path, src, memory_mb=2048) as pp:
        with pytest.raises(PolicyError) as ei:
            pp.act(STATE)
        assert ei.value.kind == "exception" and ei.value.exc_type == "MemoryError"
        assert "memory limit 2048 MiB" in ei.value.message
        assert pp.alive


@pytest.mark.parametrize("backend", [pytest.param(b, marks=pytest.mark.skipif(
    not (os.geteuid() == 0 and sb.isolation(b)["uid"]),
    reason="NPROC is only enforced for a dropped sandbox uid (bwrap/unshare as root)"))
    for b in ISOLATING_PARAMS if isinstance(b, str)] or ISOLATING_PARAMS)
def test_nproc_limit_under_a_sandbox_uid(tmp_path, backend):
    src = """
    import subprocess, numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            procs = []
            try:
                for _ in range(50):
                    procs.append(subprocess.Popen(["sleep", "30"]))
            except OSError as e:
                print("fork refused:", e)
            n = len(procs)
            for p in procs:
                p.kill(); p.wait()
            return np.r_[n / 100.0, np.zeros(11)]
    """
    with open_pp(tmp_path, src, backend, nproc=8) as pp:
        assert pp.sandbox_uid is not None and pp.sandbox_uid != 0
        n = pp.act(STATE)[0] * 100
    assert 1 <= round(n) < 8


def test_crash_reports_stderr_tail(tmp_path):
    src = """
    import os, sys, ctypes, numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            print("about to die", file=sys.stderr, flush=True)
            if obs["step"] == 0:
                os._exit(7)
            ctypes.string_at(0)                     # segfault
    """
    with open_pp(tmp_path / "a", src) as pp:
        with pytest.raises(PolicyError) as ei:
            pp.act(STATE)
        assert ei.value.kind == "crash" and "about to die" in ei.value.traceback
        assert "exit status 7" in ei.value.message
    with open_pp(tmp_path / "b", src) as pp:
        with pytest.raises(PolicyError) as ei:
            pp.act({**STATE, "step": 1})
        assert ei.value.kind == "crash"
        assert "Segmentation fault" in ei.value.traceback      # faulthandler output
        assert "policy.py" in ei.value.traceback


def test_parent_objects_not_reachable(tmp_path):
    src = """
    import sys, gc, numpy as np
    import __main__
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            heavy = [m for m in sys.modules if m.split(".")[0] in
                     ("clo", "mujoco", "robosuite", "pytest", "test_sandbox_isolation", "runtime_helpers", "hydra")]
            main_names = [n for n in vars(__main__) if not n.startswith("__")]
            leak = any(n in ("env", "sim", "pytest", "PolicyProcess") for n in main_names)
            return np.r_[len(heavy), float(leak), np.zeros(10)]
    """
    with open_pp(tmp_path, src) as pp:
        a = pp.act(STATE)
    assert a[0] == 0.0 and a[1] == 0.0


def test_startup_is_fast(tmp_path):
    with open_pp(tmp_path, CONST) as pp:
        assert pp.startup_s < 2.0          # ~0.1 s here; generous for loaded CI machines
        assert pp.act(STATE)[0] == 0.25


def test_bad_inputs_are_rejected_in_the_parent(tmp_path):
    pp = open_pp(tmp_path, CONST)
    with pytest.raises(TypeError, match="JSON"):
        PolicyProcess(tmp_path / "policy", {"x": object()}, tmp_path / "s").start()
    with pp:
        with pytest.raises(ValueError, match="twice"):
            pp.act(STATE, ["step"], {}, lambda n: 0)
        with pytest.raises(TypeError, match="complex"):
            pp.act({"c": np.zeros(2, np.complex64)})
        assert pp.act({"f16": np.zeros(2, np.float16), "np_scalar": np.float64(1.5)})[0] == 0.25


def test_sandbox_config_validation():
    with pytest.raises(ValueError):
        SandboxConfig(backend="docker")
    with pytest.raises(ValueError):
        SandboxConfig(memory_mb=0)
    assert set(sb.available_backends()) >= {"none"}


def test_cpu_limit_kills_busy_policy(tmp_path):
    src = """
    import numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            x = 0
            while True:
                x += 1
    """
    with open_pp(tmp_path, src, cpu_s=1, step_timeout_s=20) as pp:
        t0 = time.monotonic()
        with pytest.raises(PolicyError) as ei:
            pp.act(STATE)
        assert time.monotonic() - t0 < 5
    assert ei.value.kind == "crash" and "CPU time limit" in ei.value.message


@pytest.mark.parametrize("payload", ["garbage", "nested", "huge"])
def test_forged_messages_from_the_child_are_protocol_errors(tmp_path, payload):
    src = f"""
    import os, sys, struct, numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            fd = int(sys.argv[sys.argv.index("--out-fd") + 1])
            kind = {payload!r}
            if kind == "garbage":
                os.write(fd, b"\\x80\\x04\\x95 this is a pickle, not a message" * 4)
            elif kind == "nested":
                h = b"[" * 200000 + b"]" * 200000
                os.write(fd, struct.pack("<4sIQ", b"CLO1", len(h), 0) + h)
            else:
                os.write(fd, struct.pack("<4sIQ", b"CLO1", 10, 1 << 40))
            return np.zeros(12)
    """
    with open_pp(tmp_path, src) as pp:
        pgid = pp.pgid
        with pytest.raises(PolicyError) as ei:
            pp.act(STATE)
        assert ei.value.kind == "protocol"
        assert group_gone(pgid)


def test_dropping_the_object_kills_the_process(tmp_path):
    import gc
    pp = open_pp(tmp_path, CONST).start()
    pgid = pp.pgid
    assert not group_gone(pgid)
    del pp
    gc.collect()
    assert group_gone(pgid)
