"""Tests of the sandboxed policy runtime (clo.runtime). Fast: a few seconds in total."""
from __future__ import annotations

import io
import json
import os
import socket
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from clo.obs.observation import (Observation, ObservationExpired, ObservationFieldRemoved,
                                 UnknownObservationField)
from clo.runtime import backends as sb
from clo.runtime import protocol
from clo.runtime.policy_error import PolicyError
from clo.runtime.policy_process import PolicyProcess
from clo.runtime.sandbox import RUNTIME_DIR, SandboxConfig
from procs import pids_with

BACKENDS = sb.available_backends()
ISOLATING = [b for b in BACKENDS if b != "none"]
ISOLATING_PARAMS = ISOLATING or [pytest.param(
    "none", marks=pytest.mark.skip(reason="neither bwrap nor unshare works here"))]
DEFAULT = sb.resolve_backend("auto")

STATE = {
    "robot0_eef_pos": np.array([0.1, 0.2, 0.3]),
    "robot0_eef_quat": np.array([0.0, 0.0, 0.0, 1.0]),
    "robot0_joint_pos": np.arange(7, dtype=np.float64) / 10,
    "step": 0,
    "instruction": "open the drawer",
}
REMOVED_MSG = ("field 'robot0_agentview_left_depth' is not available under obs=rgb_only: the "
               "Metric 3D group is removed; choose obs=full or obs=no_geom to use it")


def make_policy(root: Path, source: str, **extra: str) -> Path:
    pdir = root / "policy"
    pdir.mkdir(parents=True, exist_ok=True)
    (pdir / "policy.py").write_text(textwrap.dedent(source))
    for name, text in extra.items():
        (pdir / f"{name}.py").write_text(textwrap.dedent(text))
    return pdir


def cfg(backend: str = "auto", **kw) -> SandboxConfig:
    kw.setdefault("step_timeout_s", 10.0)
    kw.setdefault("init_timeout_s", 20.0)
    return SandboxConfig(backend=backend, **kw)


def open_pp(tmp_path: Path, source: str, backend: str = "auto", interface=None, extra=None,
            **kw) -> PolicyProcess:
    pdir = make_policy(tmp_path, source, **(extra or {}))
    pp = PolicyProcess(pdir, interface or {"action_dim": 12}, tmp_path / "scratch",
                       cfg(backend, **kw))
    return pp


def group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


CONST = """
import numpy as np
class Policy:
    def __init__(self, interface):
        self.interface = interface
    def reset(self, obs):
        pass
    def act(self, obs):
        return np.full(12, 0.25)
"""

# ------------------------------------------------------------------------------------------
# protocol


def test_protocol_roundtrip_fd_and_stream():
    arrays = {
        "f64": np.linspace(0, 1, 7),
        "f32": np.arange(6, dtype=np.float32).reshape(2, 3),
        "i32": np.array([1, -2, 3], dtype=np.int32),
        "i64": np.array(5, dtype=np.int64),                    # 0-d
        "u8": np.arange(24, dtype=np.uint8).reshape(2, 3, 4),
        "b": np.array([True, False, True]),
        "empty": np.zeros((0, 3)),
        "strided": np.arange(20.0)[::3],                       # non-contiguous
        "big_endian": np.arange(4, dtype=">f8"),
    }
    header = {"op": "act", "step": 3, "instruction": "öffne", "nested": {"a": [1, 2.5, None]}}
    r, w = os.pipe()
    try:
        protocol.send(w, header, arrays)
        h, a = protocol.recv(r)
    finally:
        os.close(r)
        os.close(w)
    buf = io.BytesIO()
    protocol.send(buf, header, arrays)
    buf.seek(0)
    h2, a2 = protocol.recv(buf)
    for hh, aa in ((h, a), (h2, a2)):
        assert hh == header
        assert list(aa) == list(arrays)
        for k, v in arrays.items():
            assert aa[k].shape == v.shape and np.array_equal(aa[k], v), k
            assert not aa[k].flags.writeable
        assert aa["big_endian"].dtype == np.dtype("<f8")


def test_protocol_large_message_through_pipe_nonblocking():
    import threading
    img = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    r, w = os.pipe()
    os.set_blocking(w, False)
    out = {}
    t = threading.Thread(target=lambda: out.update(m=protocol.recv(r)))
    t.start()
    protocol.send(w, {"op": "field"}, {"value": img}, deadline=time.monotonic() + 10)
    t.join(10)
    os.close(r)
    os.close(w)
    assert np.array_equal(out["m"][1]["value"], img)


def test_fd_reader_back_to_back_and_large_messages():
    import threading
    r, w = os.pipe()
    big = np.arange(400_000, dtype=np.float32)            # 1.6 MB: the direct-read path
    msgs = [({"i": 0}, {"a": np.arange(3.0)}), ({"i": 1}, {}), ({"i": 2}, {"big": big}),
            ({"i": 3}, {"b": np.array([True])})]

    def writer():
        for h, a in msgs:
            protocol.send(w, h, a)

    t = threading.Thread(target=writer)
    t.start()
    reader = protocol.FdReader(r)
    got = [protocol.recv(reader, deadline=time.monotonic() + 10) for _ in msgs]
    t.join(10)
    os.close(r)
    os.close(w)
    assert [h["i"] for h, _ in got] == [0, 1, 2, 3]
    assert np.array_equal(got[2][1]["big"], big) and not got[2][1]["big"].flags.writeable
    assert np.array_equal(got[0][1]["a"], [0.0, 1.0, 2.0])
    assert got[0][1]["a"].ctypes.data % 8 == 0             # payload is 8-byte aligned
    with pytest.raises(ValueError):                         # bytes-backed: cannot be unlocked
        got[0][1]["a"].flags.writeable = True


def _raw(header_obj, payload=b"", magic=protocol.MAGIC, hlen=None, plen=None):
    hb = json.dumps(header_obj).encode()
    import struct
    return (struct.pack("<4sIQ", magic, len(hb) if hlen is None else hlen,
                        len(payload) if plen is None else plen) + hb + payload)


@pytest.mark.parametrize("data, match", [
    (_raw({"h": {}, "a": []}, magic=b"\x80\x04\x95X"), "bad magic"),      # a pickle opcode
    (_raw({"h": {}, "a": [["x", "object", [1]]]}, b"\0" * 8), "not allowed"),
    (_raw({"h": {}, "a": [["x", "float64", [3]]]}, b"\0" * 8), "do not fit"),
    (_raw({"h": {}, "a": [["x", "float64", [1]]]}, b"\0" * 16), "does not match"),
    (_raw({"h": {}, "a": [["x", "float64", [-1]]]}, b"\0" * 8), "bad shape"),
    (_raw({"h": {}, "a": [["x", "uint8", [1]], ["x", "uint8", [1]]]}, b"\0" * 9),
     "duplicate"),
    (_raw({"h": [], "a": []}), "JSON object"),
    (b"CLO1" + b"\x05\0\0\0" + b"\0" * 8 + b"{nope", "not valid JSON"),
    (_raw({"h": {}, "a": []}, plen=1 << 40), "exceeds"),
])
def test_protocol_rejects_malformed(data, match):
    with pytest.raises(protocol.ProtocolError, match=match):
        protocol.recv(io.BytesIO(data), max_size=1 << 20)


def test_protocol_truncated_and_unsendable():
    full = io.BytesIO()
    protocol.send(full, {"op": "x"}, {"a": np.zeros(100)})
    with pytest.raises(protocol.ChannelClosed):
        protocol.recv(io.BytesIO(full.getvalue()[:-10]))
    with pytest.raises(protocol.ChannelClosed):
        protocol.recv(io.BytesIO(b""))
    with pytest.raises(TypeError, match="not allowed"):
        protocol.send(io.BytesIO(), {}, {"o": np.array([object()])})
    with pytest.raises(TypeError, match="not allowed"):
        protocol.send(io.BytesIO(), {}, {"c": np.zeros(2, np.complex128)})
    with pytest.raises(TypeError, match="JSON"):
        protocol.send(io.BytesIO(), {"x": object()})
    with pytest.raises(ValueError, match="exceeds"):
        protocol.send(io.BytesIO(), {}, {"a": np.zeros(1000)}, max_size=1000)
    r, w = os.pipe()
    os.set_blocking(r, False)
    with pytest.raises(protocol.ChannelTimeout):
        protocol.recv(r, deadline=time.monotonic() + 0.05)
    os.close(r)
    os.close(w)


# ------------------------------------------------------------------------------------------
# Observation object (in-process unit test of the class the child uses)


def test_observation_mapping_semantics():
    calls = []
    img = np.zeros((2, 2, 3), np.uint8)
    obs = Observation({"a": np.ones(3)}, ["img"], {"depth": REMOVED_MSG},
                      fetch=lambda n: calls.append(n) or img)
    assert obs.keys() == ["a", "img"] and len(obs) == 2
    assert "img" in obs and "depth" not in obs and "zzz" not in obs
    assert calls == []
    assert obs["img"] is obs["img"] and calls == ["img"]
    assert not obs["img"].flags.writeable
    with pytest.raises(ObservationFieldRemoved) as ei:
        obs["depth"]
    assert str(ei.value) == REMOVED_MSG and isinstance(ei.value, KeyError)
    with pytest.raises(UnknownObservationField, match="available fields: a, img"):
        obs["zzz"]
    assert obs.get("depth", "dflt") == "dflt"
    with pytest.raises(TypeError):
        obs["a"] = 1
    obs2 = Observation({}, ["img"], {}, fetch=lambda n: img)
    obs2._expire()
    with pytest.raises(ObservationExpired):
        obs2["img"]


# ------------------------------------------------------------------------------------------
# the sandboxed process


@pytest.mark.parametrize("backend", BACKENDS)
def test_normal_policy_returns_action(tmp_path, backend):
    src = """
    import numpy as np
    from helper import gain            # a second module of the package
    class Policy:
        def __init__(self, interface):
            self.k = gain() * interface["scale"]
            self.n = 0
        def reset(self, obs):
            self.episodes = getattr(self, "episodes", 0) + 1
            self.n = 0
        def act(self, obs):
            self.n += 1
            a = np.zeros(12)
            a[:3] = obs["robot0_eef_pos"] * self.k
            a[3] = obs["step"] / 100.0
            a[4] = 1.0 if obs["instruction"] == "open the drawer" else -1.0
            a[5] = self.n / 10.0
            a[6] = self.episodes / 10.0
            a[7] = 3.0                                   # clipped to 1
            a[8] = len(obs) / 10.0
            return a.tolist() if self.n == 2 else a      # a list is accepted too
    """
    pp = open_pp(tmp_path, src, backend, interface={"scale": 2.0},
                 extra={"helper": "def gain():\n    return 1.5\n"})
    with pp:
        assert pp.backend == backend and pp.startup_s < 5
        for episode in (1, 2):
            pp.reset(STATE)
            for step in range(3):
                a = pp.act({**STATE, "step": step})
                assert a.shape == (12,) and a.dtype == np.float64 and a.flags.writeable
                np.testing.assert_allclose(a[:3], [0.3, 0.6, 0.9])
                assert a[3] == pytest.approx(step / 100)
                assert a[4] == 1.0 and a[5] == pytest.approx((step + 1) / 10)
                assert a[6] == pytest.approx(episode / 10)    # state persists across reset
                assert a[7] == 1.0 and a[8] == pytest.approx(0.5)
        assert pp.calls == 8 and pp.total_policy_s > 0
    assert not pp.alive
    pp.close()  # idempotent


def test_lazy_fields_fetched_only_when_read_and_once_per_step(tmp_path):
    src = """
    import numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            a = np.zeros(12)
            if obs["step"] % 2 == 1:                  # read the image on odd steps, twice
                img = obs["robot0_agentview_left_image"]
                img2 = obs["robot0_agentview_left_image"]
                a[0] = img.mean() / 255.0
                a[1] = 1.0 if img2 is img else -1.0
                a[2] = 1.0 if not img.flags.writeable else -1.0
            a[3] = 1.0 if "robot0_agentview_left_image" in obs else -1.0
            a[4] = 1.0 if obs.keys()[-2:] == ["robot0_agentview_left_image", "robot0_eye_in_hand_image"] else -1.0
            return a
    """
    calls = []

    def fetch(name):
        calls.append(name)
        return np.full((8, 8, 3), 51, np.uint8)

    lazy = ["robot0_agentview_left_image", "robot0_eye_in_hand_image"]
    with open_pp(tmp_path, src) as pp:
        pp.reset(STATE, lazy, {}, fetch)
        assert calls == []
        a = pp.act({**STATE, "step": 0}, lazy, {}, fetch)
        assert calls == [] and pp.last_fetches == {}          # nothing lazy read: no fetch
        assert a[3] == 1.0 and a[4] == 1.0
        a = pp.act({**STATE, "step": 1}, lazy, {}, fetch)
        assert calls == ["robot0_agentview_left_image"]       # read twice, fetched once
        assert a[0] == pytest.approx(0.2) and a[1] == 1.0 and a[2] == 1.0
        a = pp.act({**STATE, "step": 3}, lazy, {}, fetch)
        assert calls == ["robot0_agentview_left_image"] * 2   # a new step fetches again
        assert pp.fetch_counts == {"robot0_agentview_left_image": 2}


def test_lazy_field_read_after_its_step_is_an_error(tmp_path):
    src = """
    import numpy as np
    class Policy:
        def __init__(self, interface): self.prev = None
        def reset(self, obs): pass
        def act(self, obs):
            if self.prev is not None:
                self.prev["img"]
            self.prev = obs
            return np.zeros(12)
    """
    with open_pp(tmp_path, src) as pp:
        f = lambda n: np.zeros(3)
        pp.act(STATE, ["img"], {}, f)
        with pytest.raises(PolicyError) as ei:
            pp.act(STATE, ["img"], {}, f)
        assert ei.value.kind == "exception" and "ObservationExpired" in ei.value.message


def test_fetch_error_in_parent_propagates_and_process_survives(tmp_path):
    src = """
    import numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            try:
                obs["img"]
            except RuntimeError as e:
                print("policy saw:", e)
            return np.zeros(12)
    """

    def bad_fetch(name):
        raise OSError("renderer exploded")

    with open_pp(tmp_path, src) as pp:
        with pytest.raises(OSError, match="renderer exploded"):
            pp.act(STATE, ["img"], {}, bad_fetch)
        assert pp.act(STATE, ["img"], {}, lambda n: np.zeros(2)).shape == (12,)
        end = time.monotonic() + 5.0  # the stderr drain thread may lag behind on a busy machine
        while "renderer exploded" not in pp.stderr_tail and time.monotonic() < end:
            time.sleep(0.01)
        assert "renderer exploded" in pp.stderr_tail


def test_absent_field_raises_removed_with_parent_message(tmp_path):
    src = """
    import numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            a = np.zeros(12)
            try:
                obs["robot0_agentview_left_depth"]
            except KeyError as e:
                a[0] = 1.0 if type(e).__name__ == "ObservationFieldRemoved" else -1.0
                a[1] = 1.0 if "obs=rgb_only" in str(e) else -1.0
                a[2] = 1.0 if isinstance(e, obs.FieldRemoved) else -1.0
            a[3] = 1.0 if obs.get("robot0_agentview_left_depth") is None else -1.0
            a[4] = -1.0 if "robot0_agentview_left_depth" in obs else 1.0
            if obs["step"] == 1:
                obs["robot0_agentview_left_depth"]          # let it raise
            return a
    """
    absent = {"robot0_agentview_left_depth": REMOVED_MSG}
    with open_pp(tmp_path, src) as pp:
        a = pp.act(STATE, [], absent)
        np.testing.assert_array_equal(a[:5], 1.0)
        with pytest.raises(PolicyError) as ei:
            pp.act({**STATE, "step": 1}, [], absent)
        err = ei.value
        assert err.kind == "exception" and err.exc_type == "ObservationFieldRemoved"
        assert REMOVED_MSG in err.message and REMOVED_MSG in err.traceback


def test_unknown_field_and_read_only_arrays(tmp_path):
    src = """
    import numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            a = np.zeros(12)
            try:
                obs["robot0_eef_pos"][0] = 5.0
            except ValueError:
                a[0] = 1.0
            if obs["step"] == 1:
                obs["no_such_field"]
            return a
    """
    with open_pp(tmp_path, src) as pp:
        assert pp.act(STATE)[0] == 1.0
        with pytest.raises(PolicyError) as ei:
            pp.act({**STATE, "step": 1})
        assert "no_such_field" in ei.value.message and "robot0_eef_pos" in ei.value.message


@pytest.mark.parametrize("where", ["__init__", "reset", "act"])
def test_exceptions_are_reported_with_traceback(tmp_path, where):
    src = f"""
    import numpy as np
    def helper():
        raise ValueError("boom in {where}")  # THE_FAILING_LINE
    class Policy:
        def __init__(self, interface):
            if "{where}" == "__init__": helper()
        def reset(self, obs):
            if "{where}" == "reset": helper()
        def act(self, obs):
            if "{where}" == "act": helper()
            return np.zeros(12)
    """
    pp = open_pp(tmp_path, src)
    if where == "__init__":
        with pytest.raises(PolicyError) as ei:
            pp.start()
        assert not pp.alive
    else:
        pp.start()
        with pytest.raises(PolicyError) as ei:
            pp.reset(STATE)
            pp.act(STATE)
    err = ei.value
    assert err.kind == "exception" and err.where == where and err.exc_type == "ValueError"
    assert f"boom in {where}" in err.message
    assert "THE_FAILING_LINE" in err.traceback and "policy.py" in err.traceback
    assert "child.py" not in err.traceback          # our own frames are cut
    if where != "__init__":
        assert pp.alive                            # the child keeps serving
        if where == "act":
            pp.reset(STATE)
        pp.close()


def test_syntax_error_and_missing_class(tmp_path):
    with pytest.raises(PolicyError) as ei:
        open_pp(tmp_path / "a", "def broken(:\n").start()
    assert ei.value.kind == "exception" and ei.value.exc_type == "SyntaxError"
    with pytest.raises(PolicyError) as ei:
        open_pp(tmp_path / "b", "class NotPolicy: pass\n").start()
    assert ei.value.kind == "exception" and "Policy" in ei.value.message


@pytest.mark.parametrize("backend", BACKENDS)
def test_infinite_loop_times_out_and_group_is_killed(tmp_path, backend):
    src = """
    import numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            if obs["step"] == 1:
                while True:
                    pass
            return np.zeros(12)
    """
    pp = open_pp(tmp_path, src, backend, step_timeout_s=0.5).start()
    pgid = pp.pgid
    assert os.getpgid(pgid) == pgid and not group_gone(pgid)
    pp.act(STATE)
    t0 = time.monotonic()
    with pytest.raises(PolicyError) as ei:
        pp.act({**STATE, "step": 1})
    assert time.monotonic() - t0 < 3.0
    assert ei.value.kind == "timeout" and "step_timeout_s" in ei.value.message
    assert group_gone(pgid)
    with pytest.raises(PolicyError) as ei:   # later calls fail cleanly
        pp.act(STATE)
    assert ei.value.kind == "crash"


def test_episode_budget_is_cumulative_and_restarts_at_reset(tmp_path):
    src = """
    import time, numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            time.sleep(0.2)
            return np.zeros(12)
    """
    with open_pp(tmp_path, src, step_timeout_s=2.0, episode_timeout_s=0.5) as pp:
        pp.reset(STATE)
        pp.act(STATE)
        pp.act(STATE)
        pp.reset(STATE)                 # new episode: budget restarts
        pp.act(STATE)
        pp.act(STATE)
        with pytest.raises(PolicyError) as ei:
            pp.act(STATE)
        assert ei.value.kind == "timeout" and "episode_timeout_s" in ei.value.message


def test_init_timeout(tmp_path):
    src = "import time\ntime.sleep(60)\nclass Policy: pass\n"
    pp = open_pp(tmp_path, src, init_timeout_s=1.0)
    with pytest.raises(PolicyError) as ei:
        pp.start()
    assert ei.value.kind == "timeout" and ei.value.where == "__init__"
    assert group_gone(pp.pgid)


@pytest.mark.parametrize("backend", BACKENDS)
def test_grandchildren_die_on_close(tmp_path, backend):
    marker = f"98765.{os.getpid()}{len(backend)}"
    src = f"""
    import subprocess, numpy as np
    class Policy:
        def __init__(self, interface):
            self.p1 = subprocess.Popen(["sleep", "{marker}1"])
            # this one leaves the process group (setsid)
            self.p2 = subprocess.Popen(["sleep", "{marker}2"], start_new_session=True)
        def reset(self, obs): pass
        def act(self, obs): return np.zeros(12)
    """
    pp = open_pp(tmp_path, src, backend).start()
    pp.act(STATE)
    deadline = time.monotonic() + 5
    while len(pids_with(marker)) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert len(pids_with(marker)) == 2           # both sleeps run before close
    pgid = pp.pgid
    pp.close()
    assert pids_with(marker) == []
    assert group_gone(pgid) or backend == "none"  # none: killed orphans may linger as zombies


@pytest.mark.parametrize("ret, match", [
    ("np.full(12, np.nan)", "non-finite"),
    ("np.r_[np.zeros(11), np.inf]", "non-finite"),
    ("np.zeros(11)", r"shape \(11,\)"),
    ("np.zeros((1, 12))", r"shape \(1, 12\)"),
    ("None", "NoneType"),
    ("'left'", "str"),
    ("np.zeros(12, bool)", "bool"),
    ("[0.0] * 5 + [[1.0]] * 7", "list"),
    ("np.zeros(100000)", "shape"),
])
def test_bad_actions(tmp_path, ret, match):
    src = f"""
    import numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            if obs["step"] == 1:
                return np.zeros(12)
            return {ret}
    """
    with open_pp(tmp_path, src) as pp:
        with pytest.raises(PolicyError, match=match) as ei:
            pp.act(STATE)
        assert ei.value.kind == "bad_action"
        assert pp.act({**STATE, "step": 1}).shape == (12,)     # still serving


def test_action_dim_is_configurable_and_int_actions_ok(tmp_path):
    src = """
    import numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs): return np.array([1, -3, 0, 0, 0, 0, 0], dtype=np.int16)
    """
    pdir = make_policy(tmp_path, src)
    with PolicyProcess(pdir, {}, tmp_path / "s", cfg(), action_dim=7) as pp:
        np.testing.assert_array_equal(pp.act(STATE), [1, -1, 0, 0, 0, 0, 0])


def test_prints_do_not_break_the_protocol(tmp_path):
    src = """
    import os, sys, subprocess, numpy as np
    class Policy:
        def __init__(self, interface):
            print("hello from init")
        def reset(self, obs): pass
        def act(self, obs):
            print("x" * 200_000)                     # more than a pipe buffer
            sys.stdout.write("CLO1 fake header\\n"); sys.stdout.flush()
            os.write(1, b"raw fd1 write\\n")
            sys.__stdout__.write("dunder stdout\\n"); sys.__stdout__.flush()
            subprocess.run(["echo", "from a subprocess"])
            print("END-OF-ACT", file=sys.stderr)
            return np.full(12, 0.5)
    """
    with open_pp(tmp_path, src) as pp:
        for _ in range(3):
            np.testing.assert_array_equal(pp.act(STATE), 0.5)
        time.sleep(0.2)
        tail = pp.stderr_tail
        assert "END-OF-ACT" in tail and "from a subprocess" in tail
        assert len(tail) < 6000


def test_channel_fds_not_inherited(tmp_path):
    src = """
    import os, subprocess, numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            out = subprocess.run(["ls", "/proc/self/fd"], capture_output=True, text=True).stdout
            fds = sorted(int(x) for x in out.split())
            a = np.zeros(12)
            a[0] = len([f for f in fds if f > 2]) / 10      # only ls' own directory fd
            return a
    """
    with open_pp(tmp_path, src) as pp:
        assert pp.act(STATE)[0] == pytest.approx(0.1)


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
                     ("clo", "mujoco", "robosuite", "pytest", "test_runtime", "hydra")]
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


# ----------------------------------------------------------------------------------------------
# shared memory for observation arrays, constant fields sent once


SHM_POLICY = """
import numpy as np
class Policy:
    def __init__(self, interface):
        self.kept = None
    def reset(self, obs): pass
    def act(self, obs):
        a = np.zeros(12)
        img = obs["robot0_agentview_left_image"]
        big = obs["big_state"]
        a[0] = img[0, 0, 0] / 255.0
        a[1] = big[-1] / 100000.0
        a[2] = 1.0 if not img.flags.writeable and not big.flags.writeable else -1.0
        if self.kept is not None:  # an array kept from an earlier step must not change
            a[3] = 1.0 if np.array_equal(self.kept[0], self.kept[1]) else -1.0
        self.kept = (img, img.copy())
        a[4] = float(img.shape == (128, 96, 3) and img.dtype == np.uint8)
        return a
"""


@pytest.mark.parametrize("shm_mb", [64, 0])
def test_large_arrays_through_shared_memory_or_pipe(tmp_path, shm_mb):
    with open_pp(tmp_path, SHM_POLICY, shm_mb=shm_mb) as pp:
        for step in range(4):
            val = 10 * (step + 1)
            eager = {**STATE, "step": step, "big_state": np.arange(20000.0) + step}
            a = pp.act(eager, ["robot0_agentview_left_image"], {},
                       lambda name: np.full((128, 96, 3), val, np.uint8) if step % 2 == 0
                       else np.full((128, 96, 3), val, np.uint8).transpose(1, 0, 2)
                       .copy().transpose(1, 0, 2))  # non-contiguous on odd steps
            assert a[0] == pytest.approx(val / 255.0)
            assert a[1] == pytest.approx((19999 + step) / 100000.0, rel=1e-6)
            assert a[2] == 1.0 and a[4] == 1.0
            if step:
                assert a[3] == 1.0
        expect = 4 * (128 * 96 * 3 + 20000 * 8)
        assert pp.shm_bytes == (expect if shm_mb else 0)


def test_shared_memory_is_read_only_for_the_policy(tmp_path):
    src = """
    import ctypes, mmap, os
    import numpy as np

    def attempts(fd):
        def write(): os.write(fd, b"x")
        def pwrite(): os.pwrite(fd, b"x", 0)
        def truncate(): os.ftruncate(fd, 0)
        def map_rw(): mmap.mmap(fd, 4096)
        def reopen():
            rw = os.open(f"/proc/self/fd/{fd}", os.O_RDWR)
            try:
                try:
                    os.write(rw, b"x")
                finally:
                    mmap.mmap(rw, 4096)
            finally:
                os.close(rw)
        ok = 0
        for f in (write, pwrite, truncate, map_rw, reopen):
            try:
                f()
                ok += 1
            except (OSError, ValueError):
                pass
        return ok

    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            a = np.zeros(12)
            libc = ctypes.CDLL(None, use_errno=True)
            libc.mprotect.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
            with open("/proc/self/maps") as f:
                for line in f:
                    if "clo-obs" in line:
                        a[0] += 1
                        lo, hi = (int(x, 16) for x in line.split()[0].split("-"))
                        a[1] = libc.mprotect(lo, hi - lo, mmap.PROT_READ | mmap.PROT_WRITE)
            for fd in os.listdir("/proc/self/fd"):
                try:
                    name = os.readlink(f"/proc/self/fd/{fd}")
                except OSError:  # the listing's own fd
                    continue
                if "clo-obs" in name:
                    a[2] += attempts(int(fd))
            return a
    """
    with open_pp(tmp_path, src) as pp:
        a = pp.act(STATE)
    assert a[0] == 1.0          # the segment is mapped once
    assert a[1] == -1.0         # making the mapping writable fails (EACCES)
    assert a[2] == 0.0          # no write, truncate, writable map or writable re-open works


def test_constant_fields_are_sent_once_and_changes_arrive(tmp_path):
    src = """
    import numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            a = np.zeros(12)
            a[0] = len(obs["table"]) / 1000
            a[1] = obs["table"][-1]["id"] / 1000
            a[2] = 1.0 if obs["instruction"] == "open the drawer" else -1.0
            a[3] = 1.0 if "extra" in obs else -1.0
            a[4] = len(obs.lazy_fields) / 10
            a[5] = len(obs.removed) / 10
            return a
    """
    table = [{"id": i, "name": f"g{i}"} for i in range(100)]

    def check(a, expect):
        assert np.round(a[:6] * [1000, 1000, 1, 1, 10, 10]).tolist() == expect

    with open_pp(tmp_path, src) as pp:
        fetch = lambda name: None
        check(pp.act({**STATE, "table": table}, ["x"], {"r": "removed"}, fetch),
              [100, 99, 1, -1, 1, 1])
        check(pp.act({**STATE, "table": table}, ["x"], {"r": "removed"}, fetch),
              [100, 99, 1, -1, 1, 1])
        table.append({"id": 100, "name": "g100"})       # changed in place: sent again
        check(pp.act({**STATE, "table": table, "extra": 1}, ["x", "y"], {}, fetch),
              [101, 100, 1, 1, 2, 0])
        check(pp.act({**STATE, "table": table[:3]}, [], {"r": "x", "s": "y"}, fetch),
              [3, 2, 1, -1, 0, 2])
        check(pp.act({**STATE, "table": table}, [], {"r": "x", "s": "y"}, fetch),
              [101, 100, 1, -1, 0, 2])
