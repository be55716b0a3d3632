# @package _global_
# W&B tracking, opt-in: clo ... +tracking=wandb (pip install -e '.[tracking]'). After each job, a
# Hydra callback logs the finished run directory as a W&B run: the composed config, Train and
# Validation success per generation, Test success, LLM usage, the selected policy and the videos.
# Offline by default, into <sweep or run dir>/wandb/ (upload later: wandb sync DIR/wandb/offline-run-*);
# hydra.callbacks.wandb.mode=online logs straight to the server. Both trackers: +tracking=[wandb,mlflow].
hydra:
  callbacks:
    wandb:
      _target_: clo.tracking.wandb_callback.WandbCallback
      project: clo
      mode: offline
      entity: null
      dir: null        # default: the sweep directory of a multirun, else the run directory
