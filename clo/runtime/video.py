"""Rollout videos: MP4 (H.264) of the policy cameras and a front view, tiled in one frame.

A frame (:class:`RolloutFrames`) has the three policy cameras side by side on top (at the obs
resolution, shared with the policy's own reads of them, shrunk to :data:`TILE` pixels where the
obs option renders larger) and, below them, the front view (``clo.sim.contact_sheet.front_camera``:
behind and above the robot, looking at the fixture; fixed at the episode's start) as wide as the
three and :data:`FRONT_ROWS` tiles high. One frame every :data:`FRAME_STRIDE` control steps
(:data:`VIDEO_FPS`: real time), encoded with libx264 at :data:`CRF` under a :data:`MAX_RATE`
cap, so an episode of 750 steps stays well under 1 MB.

Which episodes (``runtime.video=true``): rendering is software and expensive, so a run records no
episode as it first runs it. After a Test evaluation the evaluator re-executes the Test cases of
:func:`example_cases` (the first success and the first failure, in case order) with the same
package; an episode is a function of the code and its case, so the rerun is the episode the
results row counts. Videos of one package go to ``<run>/test/videos/<digest>/`` (``digest``:
:func:`package_digest`, so two generations never overwrite each other's videos, and
``selected/policy`` finds the selected one's) with an ``index.json`` (:func:`write_index`);
``python -m multirun_analysis.videos RUN_DIR`` records the same for a run that recorded none.
"""
from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path

import numpy as np

from clo.sim.spec import CONTROL_FREQ, POLICY_CAMERAS

log = logging.getLogger(__name__)
FRAME_STRIDE = 2          # one frame every this many control steps (rendering is the cost) ...
VIDEO_FPS = CONTROL_FREQ // FRAME_STRIDE  # ... so the video plays in real time
TILE = 128                # policy camera tiles are at most this many pixels a side
FRONT_ROWS = 2            # the front view is len(POLICY_CAMERAS) tiles wide and this many high
CRF = 28                  # x264 constant rate factor (higher: smaller)
MAX_RATE = "200k"         # bit rate cap: 750 steps (37.5 s) stay under ~1 MB
INDEX = "index.json"
DIGEST_CHARS = 16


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
                pix_fmt_out="yuv420p", quality=None, macro_block_size=2, ffmpeg_log_level="error",
                output_params=["-crf", str(CRF), "-maxrate", MAX_RATE, "-bufsize", "400k",
                               "-preset", "medium", "-movflags", "+faststart", "-threads", "1"])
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


def _fit(image: np.ndarray, size: int = TILE) -> np.ndarray:
    """``image`` shrunk (nearest pixel) so that neither side exceeds ``size``."""
    h, w = image.shape[:2]
    if max(h, w) <= size:
        return image
    scale = size / max(h, w)
    rows = (np.arange(int(h * scale)) / scale).astype(int)
    cols = (np.arange(int(w * scale)) / scale).astype(int)
    return image[rows][:, cols]


class RolloutFrames:
    """The video frame of the current step: the policy cameras on top, the front view below.
    Call it once per frame (the front view's renderer is made at the first call, so a failure
    there is the video writer's, never the episode's); ``close()`` frees that renderer."""

    def __init__(self, env, builder):
        self.env, self.builder = env, builder
        self.renderer = None

    def _start(self, top: np.ndarray) -> None:
        import mujoco

        from clo.obs.renderer import SharedContextRenderer
        from clo.sim.contact_sheet import front_camera

        self.camera = front_camera(self.env)  # at the episode's start: a steady view of robot and fixture
        self.renderer = SharedContextRenderer(self.env.sim.model._model, FRONT_ROWS * top.shape[0], top.shape[1])
        flags = self.renderer.scene.flags  # the obs option's settings (shadows: ~4x the render time)
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(getattr(self.builder, "shadows", False))
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(getattr(self.builder, "reflections", False))
        self.option = mujoco.MjvOption()
        self.option.geomgroup[0] = 0  # visual geoms only, as the policy cameras

    def __call__(self) -> np.ndarray:
        tiles = [_fit(self.builder.frame(c)) for c in POLICY_CAMERAS]  # cached: shared with the policy
        top = np.concatenate(tiles, axis=1)
        if self.renderer is None:
            self._start(top)
        self.renderer.update_scene(self.env.sim.data._data, camera=self.camera, scene_option=self.option)
        self.builder.render_passes["rgb"] += 1
        frame = np.concatenate([top, self.renderer.render()], axis=0)
        return frame[: frame.shape[0] // 2 * 2, : frame.shape[1] // 2 * 2]  # yuv420p: even sides

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None


class RolloutVideo:
    """The rollout MP4 of one episode: ``add()`` once per observation (every
    :data:`FRAME_STRIDE`-th becomes a frame), ``finish()`` at the end (returns the path written,
    "" when the video failed: a by-product, logged, never raised)."""

    def __init__(self, path: Path, env, builder):
        self.writer, self.frames = VideoWriter(path), RolloutFrames(env, builder)
        self.observations = 0

    def add(self) -> None:
        if self.observations % FRAME_STRIDE == 0:
            self.writer.add(self.frames)
        self.observations += 1

    def finish(self) -> str:
        self.writer.add(self.frames)  # the state the episode ended in
        self.writer.close()
        self.frames.close()
        return str(self.writer.path) if self.writer.ok else ""


def example_cases(results) -> list:
    """The cases worth a video among ``results`` (episode results or rows with ``case_id`` and
    ``success``, in case order): the first success and the first failure."""
    picked: dict[bool, object] = {}
    for r in results:
        picked.setdefault(bool(r.success if hasattr(r, "success") else r["success"]), r)
    return sorted(picked.values(), key=lambda r: _case_id(r))


def _case_id(r) -> int:
    return int(r.case.case_id if hasattr(r, "case") else r["case_id"])


def package_digest(policy_dir: Path) -> str:
    """A policy package's identity (its files' relative paths and bytes, caches left out): the
    name of its video folder, the same for ``generations/gNN/policy`` and ``selected/policy``."""
    h = hashlib.sha256()
    for p in sorted(Path(policy_dir).rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts:
            h.update(str(p.relative_to(policy_dir)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:DIGEST_CHARS]


def read_index(video_dir: Path) -> list[dict]:
    """The entries of a video folder's index (none when it has no index)."""
    path = Path(video_dir) / INDEX
    return json.loads(path.read_text())["videos"] if path.is_file() else []


def write_index(video_dir: Path, policy_dir: Path, results) -> list[dict]:
    """Add ``results`` (re-executed episodes with a video) to the folder's index; entries name
    their MP4 relative to the folder. Returns the index's entries."""
    entries = {(e["split"], e["case_id"]): e for e in read_index(video_dir)}
    for r in results:
        if not r.video:
            continue
        path = Path(r.video)
        entries[(r.case.split, r.case.case_id)] = {
            "split": r.case.split, "case_id": int(r.case.case_id), "seed": int(r.case.seed),
            "success": bool(r.success), "steps": int(r.steps), "path": path.name,
            "bytes": path.stat().st_size}
    out = sorted(entries.values(), key=lambda e: (e["split"], e["case_id"]))
    Path(video_dir).mkdir(parents=True, exist_ok=True)
    (Path(video_dir) / INDEX).write_text(json.dumps(
        {"policy": str(policy_dir), "digest": package_digest(policy_dir), "videos": out}, indent=1))
    return out
