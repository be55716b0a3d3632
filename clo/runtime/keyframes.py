"""Key frames of Train episodes: a few policy-camera images for a vision model's feedback.

Nothing is rendered while the episode runs. :class:`KeyframeRecorder` keeps copies of the MuJoCo
data (``MjData`` copies, kinematics included: a restored ``mj_setState`` + ``mj_forward`` would
not render what the policy saw, since robosuite leaves the kinematics one physics substep behind
the state after a control step, so the copy is rendered, exactly as the live step was) at
step 0, at the first gripper contact (only where the obs option has the contact group: the
feedback never tells more than the policy could observe), at the latest phase changes of the
policy's ``phase`` label, and takes the final state (the last step, or the moment of failure)
when the episode ends. ``render`` then renders the cameras of each kept copy through the episode's
observation builder (the obs resolution and render settings; the simulator is not touched): at
most ``2 + MAX_EVENTS`` frames per episode, each one PNG with the cameras side by side (left to
right in ``cameras`` order).

Which cameras: :func:`frame_cameras` (the ``FRAME_CAMERAS`` whose RGB field the obs option has);
:func:`train_frame_cameras` adds the agent option (``agent.train_images``). Validation and Test
never ask for frames.
"""
from __future__ import annotations

import copy
import io
import logging
from collections import deque
from dataclasses import dataclass
from typing import Any, Optional

import mujoco
import numpy as np

from clo.obs.schema import present_fields
from clo.sim.spec import POLICY_CAMERAS

log = logging.getLogger(__name__)

#: the cameras a key frame shows, left to right: the left scene view and the wrist view
FRAME_CAMERAS: tuple[str, ...] = (POLICY_CAMERAS[0], POLICY_CAMERAS[2])
#: event frames (contact, phase changes) per episode, besides the first and the last
MAX_EVENTS = 2
KINDS = ("first", "phase", "contact", "last")


@dataclass(frozen=True)
class KeyFrame:
    kind: str                 # one of KINDS
    step: int                 # the observation's step index (0 at reset)
    cameras: tuple[str, ...]  # left to right in the image
    png: bytes

    @property
    def camera(self) -> str:
        return "+".join(self.cameras)

    def file_name(self, case_id: int) -> str:
        return f"case_{case_id}_{self.kind}_s{self.step}.png"


def frame_cameras(option: str, cameras: tuple[str, ...] = FRAME_CAMERAS) -> tuple[str, ...]:
    """The ``cameras`` whose RGB image the obs ``option`` lets the policy read."""
    present = {f.name for f in present_fields(option)}
    return tuple(c for c in cameras if f"{c}_image" in present)


def train_frame_cameras(job: Any) -> tuple[str, ...]:
    """Cameras of the Train key frames of a job: none unless ``agent.train_images`` is on."""
    if not bool(getattr(job.agent, "train_images", False)):
        return ()
    return frame_cameras(job.obs.option)


def encode_png(image: np.ndarray) -> bytes:
    from PIL import Image  # a dependency of matplotlib

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(buf, format="PNG")  # optimize=True: 3% smaller, 4x slower
    return buf.getvalue()


def decode_png(data: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


class KeyframeRecorder:
    """The key states of one episode (see the module docstring); ``observe`` once per step."""

    def __init__(self, env: Any, cameras: tuple[str, ...]):
        self.env, self.cameras = env, tuple(cameras)
        self.first: Optional[tuple[int, mujoco.MjData]] = None
        self.contact: Optional[tuple[int, mujoco.MjData]] = None
        self.phases: deque = deque(maxlen=MAX_EVENTS)
        self._last_phase: Optional[str] = None

    def _copy(self) -> mujoco.MjData:
        return copy.copy(self.env.sim.data._data)  # ~1 ms: state and kinematics

    def observe(self, step: int, phase: Optional[str], contact: Optional[bool]) -> None:
        """The observation of ``step`` the policy acted on (before the simulator steps);
        ``phase``: the label it reported for it; ``contact``: gripper contact, None when the obs
        option has no contact group."""
        phase = phase or ""
        if self.first is None:
            self.first = (step, self._copy())
        elif phase != self._last_phase:
            self.phases.append((step, self._copy()))
        if contact and self.contact is None:
            self.contact = (step, self._copy())
        self._last_phase = phase

    def events(self, last_step: int) -> list[tuple[str, int, mujoco.MjData]]:
        """At most MAX_EVENTS: the first contact, then the latest phase changes, in step order."""
        first = self.first[0] if self.first is not None else 0
        out = [("contact", *self.contact)] if self.contact is not None else []
        for step, data in reversed(self.phases):
            if all(step != s for _, s, _ in out):
                out.append(("phase", step, data))
        out = [e for e in out if first < e[1] < last_step][:MAX_EVENTS]
        return sorted(out, key=lambda e: e[1])

    def render(self, builder: Any, last_step: int) -> list[KeyFrame]:
        """Render the kept states and the current one (the last step: rendered live, shared with
        a video's last frame). A failure is logged and yields no frames (a by-product)."""
        if not self.cameras:
            return []
        states: list = [("first", *self.first)] if self.first is not None else []
        states += self.events(last_step)
        if not states or states[0][1] < last_step:
            states.append(("last" if states else "first", last_step, None))
        try:
            frames = []
            for kind, step, data in states:
                images = [builder.frame(c) if data is None else builder.render_rgb(c, data) for c in self.cameras]
                frames.append(KeyFrame(kind, int(step), self.cameras, encode_png(np.concatenate(images, axis=1))))
            return frames
        except Exception as exc:  # noqa: BLE001 - never fails the episode
            log.warning("could not render the key frames: %s: %s", type(exc).__name__, exc)
            return []
