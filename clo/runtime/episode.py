"""Run one episode: the simulator in this process, the policy in its sandboxed process."""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from clo.obs.builder import ObservationBuilder
from clo.runtime.policy_process import PolicyError, PolicyProcess
from clo.runtime.sandbox import SandboxConfig
from clo.sim.cases import Case
from clo.sim.spec import POLICY_CAMERAS

log = logging.getLogger(__name__)
VIDEO_CAMERA = POLICY_CAMERAS[0]  # robot0_agentview_left
VIDEO_FPS = 20                    # the control frequency: the video plays in real time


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
    #: renderer passes by kind (rgb/depth/segmentation), incl. video frames; lazy-field reads
    render_passes: dict = field(default_factory=dict)
    fetch_counts: dict = field(default_factory=dict)
    video: str = ""              # path of the MP4 of the left camera ("" if none was asked for)
    #: latched task state (microwave/coffee machine on) at the start and the end of the episode;
    #: it is not part of the MuJoCo state, so the episode record keeps it
    latches: dict = field(default_factory=dict)

    @property
    def executed(self) -> bool:
        """False when the policy failed before a single simulator step (not executable)."""
        return not (self.error and self.steps == 0)

    def summary(self) -> dict:
        return {"case_id": self.case.case_id, "split": self.case.split, "seed": self.case.seed,
                "success": self.success, "steps": self.steps, "horizon": self.horizon,
                "error": self.error, "error_kind": self.error_kind, "error_step": self.error_step,
                "sim_s": round(self.sim_s, 3), "policy_s": round(self.policy_s, 3)}


class VideoWriter:
    """MP4 (H.264, yuv420p) from RGB frames through imageio-ffmpeg; opened at the first frame."""

    def __init__(self, path: Path, fps: int = VIDEO_FPS):
        self.path, self.fps = Path(path), fps
        self._gen = None
        self.frames = 0
        self.error = ""  # a video is a by-product: a failure is logged, never raised

    def add(self, frame) -> None:
        """Append ``frame`` (an RGB array, or a callable returning one)."""
        if self.error:
            return
        try:
            self._add(frame() if callable(frame) else frame)
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            log.warning("could not write the episode video %s: %s", self.path, self.error)
            self.close()

    def _add(self, frame: np.ndarray) -> None:
        if self._gen is None:
            import imageio_ffmpeg
            self.path.parent.mkdir(parents=True, exist_ok=True)
            h, w = frame.shape[:2]
            self._gen = imageio_ffmpeg.write_frames(
                str(self.path), (w, h), fps=self.fps, codec="libx264", pix_fmt_in="rgb24",
                pix_fmt_out="yuv420p", quality=7, macro_block_size=2,
                ffmpeg_log_level="error", output_params=["-threads", "1"])
            self._gen.send(None)
        self._gen.send(np.ascontiguousarray(frame))
        self.frames += 1

    def close(self) -> None:
        gen, self._gen = self._gen, None
        if gen is not None:
            try:
                gen.close()
            except Exception as exc:
                self.error = self.error or f"{type(exc).__name__}: {exc}"
                log.warning("could not finish the episode video %s: %s", self.path, exc)

    @property
    def ok(self) -> bool:
        return self.frames > 0 and not self.error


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
                scratch_dir: Path, horizon: int, video_path: Path | None = None) -> EpisodeResult:
    """One episode of ``case``. ``video_path``: also write an MP4 of the left camera there (one
    frame per observation, so a policy's own read of that image is not rendered twice)."""
    t0 = time.perf_counter()
    env.reset_to_case(case)
    start_latches = env.latch_state()
    builder = ObservationBuilder(env, obs_cfg.option, height=obs_cfg.height, width=obs_cfg.width,
                                 shadows=obs_cfg.shadows, reflections=obs_cfg.reflections)
    interface = dict(interface, instruction=env.instruction())
    trace = Trace()
    result = EpisodeResult(case=case, success=False, steps=0, horizon=horizon)
    sim_s = time.perf_counter() - t0
    scratch_dir.mkdir(parents=True, exist_ok=True)
    video = VideoWriter(video_path) if video_path is not None else None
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
            if video is not None:
                video.add(lambda: builder.frame(VIDEO_CAMERA))  # the frame the policy acted on
            builder.record_action(action)
            success = env.step_action(action)
            result.steps = t + 1
            builder.begin_step()
            if success:
                result.success = True
                break
            eager = builder.eager()
            sim_s += time.perf_counter() - ts
    except PolicyError as err:
        result.error, result.error_kind = str(err), err.kind
        result.traceback = err.traceback or err.stderr_tail
        result.error_step = result.steps
    finally:
        proc.close()
        if video is not None:
            video.add(lambda: builder.frame(VIDEO_CAMERA))  # the state the episode ended in
            video.close()
            result.video = str(video_path) if video.ok else ""
        builder.close()
    result.sim_s = sim_s
    result.policy_s = proc.total_policy_s
    result.trace = trace.to_dict()
    result.latches = {"start": start_latches, "end": env.latch_state()}
    result.render_passes = dict(builder.render_passes)
    result.fetch_counts = dict(proc.fetch_counts)
    return result
