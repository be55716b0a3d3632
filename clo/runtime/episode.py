"""Run one episode: the simulator in this process, the policy in its sandboxed process."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from clo.obs.builder import ObservationBuilder
from clo.runtime.policy_process import PolicyError, PolicyProcess
from clo.runtime.sandbox import SandboxConfig
from clo.sim.cases import Case


@dataclass
class EpisodeResult:
    """Outcome of one episode, with a compact trace for Train feedback."""

    case: Case
    success: bool
    steps: int
    horizon: int
    error: str = ""              # "" or "[kind] message"
    error_kind: str = ""
    traceback: str = ""
    error_step: int | None = None
    sim_s: float = 0.0
    policy_s: float = 0.0
    trace: dict = field(default_factory=dict)

    @property
    def executed(self) -> bool:
        """False when the policy failed before a single simulator step (not executable)."""
        return not (self.error and self.steps == 0)

    def summary(self) -> dict:
        return {"case_id": self.case.case_id, "split": self.case.split, "seed": self.case.seed,
                "success": self.success, "steps": self.steps, "horizon": self.horizon,
                "error": self.error, "error_kind": self.error_kind, "error_step": self.error_step,
                "sim_s": round(self.sim_s, 3), "policy_s": round(self.policy_s, 3)}


class Trace:
    """Per-step robot state and actions, kept as arrays (small: ~30 floats per step)."""

    def __init__(self):
        self.actions, self.eef, self.gripper, self.contact, self.phase = [], [], [], [], []

    def add(self, eager: dict, action: np.ndarray, phase: str | None) -> None:
        self.actions.append(np.round(action, 4))
        self.eef.append(np.round(np.asarray(eager.get("robot0_eef_pos", np.full(3, np.nan))), 4))
        self.gripper.append(np.round(np.asarray(eager.get("robot0_gripper_qpos", np.full(2, np.nan))), 4))
        self.contact.append(bool(eager.get("contact_gripper", False)))
        self.phase.append(phase or "")

    def to_dict(self) -> dict:
        return {"actions": np.array(self.actions).reshape(-1, 12), "eef_pos": np.array(self.eef).reshape(-1, 3),
                "gripper_qpos": np.array(self.gripper).reshape(-1, 2), "contact_gripper": np.array(self.contact),
                "phase": list(self.phase)}


def run_episode(env, case: Case, policy_dir: Path, interface: dict, obs_cfg, sandbox: SandboxConfig,
                scratch_dir: Path, horizon: int) -> EpisodeResult:
    t0 = time.perf_counter()
    env.reset_to_case(case)
    builder = ObservationBuilder(env, obs_cfg.option, height=obs_cfg.height, width=obs_cfg.width,
                                 shadows=obs_cfg.shadows, reflections=obs_cfg.reflections)
    interface = dict(interface, instruction=env.instruction())
    trace = Trace()
    result = EpisodeResult(case=case, success=False, steps=0, horizon=horizon)
    sim_s = time.perf_counter() - t0
    scratch_dir.mkdir(parents=True, exist_ok=True)
    proc = PolicyProcess(policy_dir, interface, scratch_dir, sandbox)
    try:
        proc.start()
        builder.begin_step()
        eager = builder.eager()
        proc.reset(eager, builder.lazy, builder.absent, builder.fetch)
        for t in range(horizon):
            action = proc.act(eager, builder.lazy, builder.absent, builder.fetch)
            trace.add(eager, action, proc.last_phase)
            ts = time.perf_counter()
            builder.record_action(action)
            success = env.step_action(action)
            result.steps = t + 1
            if success:
                result.success = True
                break
            builder.begin_step()
            eager = builder.eager()
            sim_s += time.perf_counter() - ts
    except PolicyError as err:
        result.error, result.error_kind = str(err), err.kind
        result.traceback = err.traceback or err.stderr_tail
        result.error_step = result.steps
    finally:
        proc.close()
        builder.close()
    result.sim_s = sim_s
    result.policy_s = proc.total_policy_s
    result.trace = trace.to_dict()
    return result
