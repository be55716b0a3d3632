"""Tests of the sandboxed policy process (clo.runtime.policy_process): actions, lazy fields,
errors, timeouts and the process group's end. Fast: a few seconds in total."""
from __future__ import annotations

import os
import time

import numpy as np
import pytest

from clo.runtime.policy_error import PolicyError
from clo.runtime.policy_process import PolicyProcess
from procs import pids_with
from runtime_helpers import (BACKENDS, REMOVED_MSG, STATE,
                             cfg, group_gone, make_policy, open_pp)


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
