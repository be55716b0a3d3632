"""Policies, sandbox configs and sample observations shared by the runtime tests
(test_runtime_protocol, test_policy_process, test_sandbox_isolation, test_runtime_shm)."""
from __future__ import annotations

import os
import textwrap
from pathlib import Path

import numpy as np
import pytest

from clo.runtime import backends as sb
from clo.runtime.policy_process import PolicyProcess
from clo.runtime.sandbox import SandboxConfig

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
