"""Tests of shared memory for observation arrays and of constant fields sent once
(clo.runtime). Fast."""
from __future__ import annotations


import numpy as np
import pytest

from runtime_helpers import (STATE,
                             open_pp)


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
