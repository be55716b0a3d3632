"""Episode videos: MP4 (H.264) of the left policy camera, written as the episode runs."""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from clo.sim.spec import CONTROL_FREQ, POLICY_CAMERAS

log = logging.getLogger(__name__)
VIDEO_CAMERA = POLICY_CAMERAS[0]  # robot0_agentview_left
VIDEO_FPS = CONTROL_FREQ  # one frame per control step: the video plays in real time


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
