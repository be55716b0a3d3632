"""Train robomimic's BC-Transformer-GMM on a clo demo file, with a checkpoint per epoch and resume.

RoboCasa's recipe on robomimic 0.3.0 (its ``bc_transformer.json`` template): ``config_factory("bc")``
with ``algo.transformer.enabled`` and ``algo.gmm.enabled`` (5 modes, low-noise eval), no MLP after
the transformer, AdamW with L2 0.01 at a constant learning rate, RGB cameras through
``VisualCore`` (backbone from the schedule, ``SpatialSoftmax`` with 32 key points, 64 features,
``CropRandomizer`` at 116/128 of the image side, rounded to even: 116 of 128, as RoboCasa), and robomimic's
``SequenceDataset`` with ``frame_stack = context_length``, ``seq_length = 1`` and frame padding.

The demos (``clo.demos.hdf5.record_demos(..., camera_fields=...)``) hold the camera images at
the run's obs size; when ``schedule['image_size']`` is smaller, the images are reduced on load with
the policy package's own :func:`~clo.bc.policy_package.policy.block_mean`, which the policy
applies to the runtime's images at test time (train and test images are computed identically).

Checkpoints: ``out_dir/checkpoints/epoch_NNN.pth`` written by robomimic's
``TrainUtils.save_model`` (so ``FileUtils.policy_from_checkpoint`` loads it), with the optimizer
state, the epoch and the training time added, written to a temporary file and renamed. A new call
resumes after the newest complete checkpoint. ``train_state.json`` beside them repeats the
epoch count and the training time.

TensorBoard: ``out_dir/tensorboard/`` gets one scalar per epoch for each number robomimic's
``run_epoch`` reports (``train/Loss``, the log-likelihood, the data-loading and batch times), as
robomimic's own trainer logs them; a resumed run appends from the epoch it resumes at.
"""

from __future__ import annotations

import json
import logging
import os
import re
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

import robomimic.utils.file_utils as FileUtils
import robomimic.utils.obs_utils as ObsUtils
import robomimic.utils.train_utils as TrainUtils
from robomimic.algo import algo_factory
from robomimic.config import config_factory
from robomimic.utils.dataset import SequenceDataset

from clo.bc.policy_package.policy import block_mean

log = logging.getLogger(__name__)

CHECKPOINT_RE = re.compile(r"epoch_(\d{3,})\.pth")
STATE_FILE = "train_state.json"


def make_config(dataset: Path, schedule: dict, cameras: list[str], low_dim: list[str], seed: int):
    """robomimic's BC config for BC-Transformer-GMM with this schedule (RoboCasa's recipe)."""
    config = config_factory("bc")
    size, context = int(schedule["image_size"]), int(schedule["context_length"])
    with config.values_unlocked():
        config.experiment.name = "bc_transformer"
        config.experiment.validate = False
        config.experiment.rollout.enabled = False
        config.experiment.epoch_every_n_steps = schedule["steps_per_epoch"]
        train = config.train
        train.data, train.seed, train.cuda = str(dataset), seed, schedule["device"] == "cuda"
        train.num_data_workers = int(schedule["num_data_workers"])
        train.hdf5_cache_mode, train.hdf5_load_next_obs = "low_dim", False
        train.frame_stack, train.seq_length = context, 1
        train.pad_frame_stack, train.pad_seq_length = True, True
        train.dataset_keys = ["actions"]
        train.batch_size, train.num_epochs = int(schedule["batch_size"]), int(schedule["epochs"])
        policy = config.algo.optim_params.policy
        policy.optimizer_type = "adamw"
        policy.learning_rate.initial = float(schedule["lr"])
        policy.learning_rate.epoch_schedule = []  # constant learning rate
        policy.regularization.L2 = 0.01
        config.algo.actor_layer_dims = ()
        config.algo.gmm.enabled = True
        transformer = config.algo.transformer
        transformer.enabled, transformer.context_length = True, context
        transformer.embed_dim = int(schedule["embed_dim"])
        transformer.num_layers, transformer.num_heads = int(schedule["num_layers"]), int(schedule["num_heads"])
        config.observation.modalities.obs.rgb = list(cameras)
        config.observation.modalities.obs.low_dim = list(low_dim)
        rgb = config.observation.encoder.rgb
        rgb.core_class = "VisualCore"
        rgb.core_kwargs.feature_dimension = 64
        rgb.core_kwargs.backbone_class = schedule["backbone"]
        rgb.core_kwargs.backbone_kwargs = {"pretrained": False, "input_coord_conv": False}
        rgb.core_kwargs.pool_class = "SpatialSoftmax"
        rgb.core_kwargs.pool_kwargs = {
            "num_kp": 32,
            "learnable_temperature": False,
            "temperature": 1.0,
            "noise_std": 0.0,
        }
        rgb.obs_randomizer_class = "CropRandomizer"
        crop = 2 * round(size * 58 / 128)  # even (ShallowConv's output shape assumes it): 116 of 128
        rgb.obs_randomizer_kwargs = {"crop_height": crop, "crop_width": crop, "num_crops": 1, "pos_enc": False}
    return config


class DemoDataset(SequenceDataset):
    """robomimic's ``SequenceDataset`` with the camera images held in memory at ``image_size``
    (reduced by :func:`block_mean` once, on load); every other key is read as robomimic reads it."""

    def __init__(self, *args, image_keys: list[str], image_size: int, **kwargs):
        super().__init__(*args, **kwargs)
        self.images = {
            ep: {k: block_mean(self.hdf5_file[f"data/{ep}/obs/{k}"][()], image_size) for k in image_keys}
            for ep in self.demos
        }
        self.close_and_delete_hdf5_handle()

    def get_dataset_for_ep(self, ep, key):
        prefix, _, name = key.partition("/")
        if prefix == "obs" and name in self.images.get(ep, {}):
            return self.images[ep][name]
        return super().get_dataset_for_ep(ep, key)


def _shape_meta(dataset: Path, config, cameras: list[str], size: int) -> dict:
    shape_meta = FileUtils.get_shape_metadata_from_dataset(str(dataset), all_obs_keys=config.all_obs_keys)
    for k in cameras:  # the model sees the reduced images
        shape_meta["all_shapes"][k] = [shape_meta["all_shapes"][k][0], size, size]
    return shape_meta


def latest_checkpoint(ckpt_dir: Path) -> tuple[int, Path | None]:
    """(epoch, path) of the newest complete checkpoint; (0, None) when there is none."""
    found = [(int(m.group(1)), p) for p in ckpt_dir.glob("epoch_*.pth") if (m := CHECKPOINT_RE.fullmatch(p.name))]
    return max(found) if found else (0, None)


def _atomic_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def _save(model, config, env_meta, shape_meta, path: Path, epoch: int, train_s: float) -> None:
    """robomimic's checkpoint plus what resuming needs, written to a temporary file, then renamed."""
    tmp = path.with_name(path.name + ".tmp")
    TrainUtils.save_model(model, config, env_meta, shape_meta, str(tmp))
    params = torch.load(tmp, map_location="cpu", weights_only=False)
    params["optimizers"] = {k: opt.state_dict() for k, opt in model.optimizers.items()}
    params["epoch"], params["train_s"] = epoch, train_s
    torch.save(params, tmp)
    os.replace(tmp, path)


def _resume(model, ckpt_dir: Path) -> tuple[int, float]:
    """Load the newest checkpoint's weights and optimizer state; (its epoch, its training time)."""
    epoch, path = latest_checkpoint(ckpt_dir)
    if path is None:
        return 0, 0.0
    params = torch.load(path, map_location=model.device, weights_only=False)
    model.deserialize(params["model"])
    for k, state in params.get("optimizers", {}).items():
        model.optimizers[k].load_state_dict(state)
    log.info("resuming after epoch %d (%s)", epoch, path.name)
    return epoch, float(params.get("train_s", 0.0))


def _loader(dataset: Path, config, cameras: list[str], size: int) -> DataLoader:
    data = DemoDataset(
        str(dataset),
        obs_keys=config.all_obs_keys,
        dataset_keys=config.train.dataset_keys,
        frame_stack=config.train.frame_stack,
        seq_length=config.train.seq_length,
        pad_frame_stack=True,
        pad_seq_length=True,
        hdf5_cache_mode="low_dim",
        hdf5_use_swmr=config.train.hdf5_use_swmr,
        load_next_obs=False,
        image_keys=cameras,
        image_size=size,
    )
    return DataLoader(
        data,
        batch_size=config.train.batch_size,
        shuffle=True,
        drop_last=False,
        num_workers=config.train.num_data_workers,
    )


def _seed(seed: int, device: str) -> None:
    np.random.seed(seed)
    torch.manual_seed(seed)
    if device == "cpu":  # half the cores: on a shared 2-core machine 2 threads ran a step ~6x slower than 1
        torch.set_num_threads(max(1, len(os.sched_getaffinity(0)) // 2))


def train_bc(
    dataset: Path,
    out_dir: Path,
    schedule: dict,
    cameras: list[str],
    low_dim: list[str],
    seed: int = 0,
    progress: bool = True,
    keep_checkpoints: int | None = None,
) -> dict:
    """Train for ``schedule['epochs']`` epochs in all, resuming after the newest checkpoint in
    ``out_dir/checkpoints``. ``keep_checkpoints``: how many of the newest epoch checkpoints to keep
    (None: all). Returns the last checkpoint, the epochs, the training time over this and earlier
    calls, the number of trainable parameters, the epoch resumed from (0: a fresh start) and the
    schedule."""
    dataset, out_dir = Path(dataset), Path(out_dir)
    ckpt_dir = out_dir / "checkpoints"
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    size, epochs = int(schedule["image_size"]), int(schedule["epochs"])
    _seed(seed, schedule["device"])
    config = make_config(dataset, schedule, cameras, low_dim, seed)
    ObsUtils.initialize_obs_utils_with_config(config)
    shape_meta = _shape_meta(dataset, config, cameras, size)
    env_meta = FileUtils.get_env_metadata_from_dataset(str(dataset))
    device = torch.device(schedule["device"])
    model = algo_factory(
        config.algo_name, config, obs_key_shapes=shape_meta["all_shapes"], ac_dim=shape_meta["ac_dim"], device=device
    )
    parameters = sum(p.numel() for p in model.nets.parameters() if p.requires_grad)
    resumed, train_s = _resume(model, ckpt_dir)
    loader = _loader(dataset, config, cameras, size) if resumed < epochs else None
    board = SummaryWriter(str(out_dir / "tensorboard"), purge_step=resumed + 1) if resumed < epochs else None
    for epoch in tqdm(
        range(resumed + 1, epochs + 1), desc="bc epochs", initial=resumed, total=epochs, disable=not progress
    ):
        t = time.time()
        step_log = TrainUtils.run_epoch(model, loader, epoch, num_steps=schedule["steps_per_epoch"])
        model.on_epoch_end(epoch)
        train_s += time.time() - t
        log.info(
            "bc epoch %d/%d: loss %.4f (%.1f s; data loading %.1f s, training %.1f s)",
            epoch,
            epochs,
            step_log["Loss"],
            time.time() - t,
            60 * step_log["Time_Data_Loading"],
            60 * step_log["Time_Train_Batch"],
        )
        _log_scalars(board, step_log, epoch)
        _save(model, config, env_meta, shape_meta, ckpt_dir / f"epoch_{epoch:03d}.pth", epoch, train_s)
        _atomic_json(ckpt_dir / STATE_FILE, {"epochs": epoch, "train_s": train_s, "parameters": parameters})
        _prune(ckpt_dir, keep_checkpoints)
    if board is not None:
        board.close()
    last_epoch, last = latest_checkpoint(ckpt_dir)
    return {
        "checkpoint": str(last),
        "epochs": last_epoch,
        "train_s": train_s,
        "parameters": parameters,
        "resumed_from_epoch": resumed,
        "schedule": dict(schedule),
    }


def _log_scalars(board, step_log: dict, epoch: int) -> None:
    """Every number of an epoch's ``run_epoch`` log as ``train/<name>`` at step ``epoch``."""
    for name, value in step_log.items():
        if isinstance(value, (int, float, np.floating, np.integer)):
            board.add_scalar(f"train/{name}", float(value), epoch)
    board.flush()


def _prune(ckpt_dir: Path, keep: int | None) -> None:
    if keep is None:
        return
    found = sorted((int(m.group(1)), p) for p in ckpt_dir.glob("epoch_*.pth") if (m := CHECKPOINT_RE.fullmatch(p.name)))
    for _, path in found[:-keep] if keep > 0 else []:
        path.unlink()
