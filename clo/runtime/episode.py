"""The episode loop: the simulator in this process, a controller choosing each action.

``run_episode(env, controller, case, horizon, obs)`` is the one loop: the iterative method and
``method=evaluate`` run it with a policy package in its sandboxed process
(:class:`clo.runtime.package.PackageController`, through the evaluator), the online baseline with
the model acting through :class:`clo.method.online.controller.OnlineController`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from clo.obs.builder import ObservationBuilder
from clo.protocols import ControllerError, PolicyController
from clo.runtime.keyframes import KeyframeRecorder
from clo.runtime.video import RolloutVideo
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
    #: renderer passes by kind (rgb/depth/segmentation), incl. video and key frames; lazy-field reads
    render_passes: dict = field(default_factory=dict)
    fetch_counts: dict = field(default_factory=dict)
    video: str = ""              # path of the rollout MP4 (clo.runtime.video; "" if none was asked for)
    #: latched task state (microwave/coffee machine on) at the start and the end of the episode;
    #: it is not part of the MuJoCo state, so the episode record keeps it
    latches: dict = field(default_factory=dict)
    #: Train key frames (clo.runtime.keyframes.KeyFrame), when the evaluation asked for them
    frames: list = field(default_factory=list)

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


def run_episode(env, controller: PolicyController, case: Case, horizon: int, obs,
                video_path: Path | None = None, frame_cameras: tuple[str, ...] = ()) -> EpisodeResult:
    """One episode of ``case`` under ``controller``; ``obs``: the observation settings (an
    ``ObsConfig``). ``video_path``: also write a rollout MP4 there (``clo.runtime.video``: the policy
    cameras, shared with the policy's own reads, and a front view; one frame per observation). ``frame_cameras``:
    key frames of these cameras (``clo.runtime.keyframes``; rendered after the episode)."""
    t0 = time.perf_counter()
    env.reset_to_case(case)
    start_latches = env.latch_state()
    builder = ObservationBuilder(env, obs.option, height=obs.height, width=obs.width,
                                 shadows=obs.shadows, reflections=obs.reflections)
    trace = Trace()
    result = EpisodeResult(case=case, success=False, steps=0, horizon=horizon)
    sim_s = time.perf_counter() - t0
    video = RolloutVideo(video_path, env, builder) if video_path is not None else None
    keys = KeyframeRecorder(env, frame_cameras) if frame_cameras else None
    try:
        controller.start(env.instruction())
        builder.begin_step()
        step = builder.observation()
        controller.reset(step)
        for t in range(horizon):
            action = controller.act(step)
            trace.add(step.eager, action, controller.phase)
            if keys is not None:
                keys.observe(t, controller.phase, step.eager.get("contact_gripper"))
            ts = time.perf_counter()
            if video is not None:
                video.add()  # the frame the policy acted on
            builder.record_action(action)
            success = env.step_action(action)
            result.steps = t + 1
            builder.begin_step()
            if success:
                result.success = True
                break
            step = builder.observation()
            sim_s += time.perf_counter() - ts
    except ControllerError as err:
        result.error, result.error_kind, result.traceback = str(err), err.kind, err.details
        result.error_step = result.steps if err.at_step else None
    finally:
        controller.close()
        if video is not None:
            result.video = video.finish()  # with the state the episode ended in
        if keys is not None:
            result.frames = keys.render(builder, result.steps)
        builder.close()
    result.sim_s = sim_s
    result.policy_s = controller.policy_s
    result.trace = trace.to_dict()
    result.latches = {"start": start_latches, "end": env.latch_state()}
    result.render_passes = dict(builder.render_passes)
    result.fetch_counts = dict(controller.fetch_counts)
    return result
