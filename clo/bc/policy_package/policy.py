"""A robomimic BC-Transformer checkpoint as a clo policy package (stand-alone: never imports clo).

The package folder holds this file and ``checkpoint.pth`` (saved by ``clo.bc.train``). ``Policy``
loads it with robomimic's ``FileUtils.policy_from_checkpoint`` on the CPU, reads only the
observation fields the model was trained on, keeps the last ``context_length`` of them (at the
start of an episode the first observation is repeated, as robomimic's ``FrameStackWrapper`` and
the training set's frame padding do) and returns the model's action for the newest step.

Images: the runtime renders camera fields at the run's obs size (default 128x128). When the
checkpoint was trained at a smaller ``image_size`` that divides it, every image is reduced with
:func:`block_mean`, the same function ``clo.bc.train`` applies to the demos' images (recorded at
the run's obs size) when it loads them, so training and test images are computed identically.
"""

import collections
import os

import numpy as np

CHECKPOINT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "checkpoint.pth")


def block_mean(images, size):
    """``(..., H, W, C)`` uint8 images reduced to ``(..., size, size, C)`` by averaging
    ``H/size x W/size`` pixel blocks (rounded to uint8); unchanged when already that size."""
    images = np.asarray(images)
    h, w = images.shape[-3], images.shape[-2]
    if (h, w) == (size, size):
        return images
    if h % size or w % size:
        raise ValueError(f"images of {h}x{w} cannot be block-averaged to {size}x{size}")
    blocks = images.reshape(*images.shape[:-3], size, h // size, size, w // size, images.shape[-1])
    return np.rint(blocks.mean(axis=(-4, -2), dtype=np.float32)).astype(np.uint8)


class Policy:
    def __init__(self, interface, checkpoint=CHECKPOINT):
        import torch
        import robomimic.utils.file_utils as FileUtils
        import robomimic.utils.obs_utils as ObsUtils

        torch.set_num_threads(1)
        self._torch, self._obs_utils = torch, ObsUtils
        self.model, ckpt = FileUtils.policy_from_checkpoint(ckpt_path=checkpoint, device=torch.device("cpu"))
        shapes = ckpt["shape_metadata"]["all_shapes"]
        self.keys = list(ckpt["shape_metadata"]["all_obs_keys"])
        self.image_size = {k: int(shapes[k][-1]) for k in self.keys if ObsUtils.key_is_obs_modality(k, "rgb")}
        self.context = int(self.model.policy.context_length)
        self.action_dim = int(interface.get("action_dim", 12)) if interface else 12
        self.frames = collections.deque(maxlen=self.context)
        self.phase = "bc-transformer"

    def _frame(self, obs):
        """This step's model inputs: the model's fields only (camera reads cost rendering)."""
        frame = {}
        for k in self.keys:
            value = np.asarray(obs[k])
            frame[k] = block_mean(value, self.image_size[k]) if k in self.image_size else value.astype(np.float32)
        return frame

    def reset(self, obs):
        self.frames.clear()
        self.model.start_episode()
        self._torch.manual_seed(0)  # the GMM head samples: one episode is a function of its inputs

    def act(self, obs):
        frame = self._frame(obs)
        if not self.frames:
            self.frames.extend([frame] * self.context)
        else:
            self.frames.append(frame)
        stacked = {k: np.stack([f[k] for f in self.frames]) for k in self.keys}
        with self._torch.no_grad():
            action = self.model(self._obs_utils.process_obs_dict(stacked))
        action = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)
        if action.shape != (self.action_dim,):
            raise ValueError(f"the checkpoint gives actions of shape {action.shape}, not ({self.action_dim},)")
        return action
