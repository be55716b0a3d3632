# @package hydra.launcher
# A Slurm template: clo -m hydra/launcher=slurm hydra.launcher.partition=gpu experiment=table1_source
# Each sweep job becomes one Slurm job (submitit). Size cpus_per_task to runtime.workers + 1.
defaults:
  - submitit_slurm

partition: null          # your cluster's partition (required by most clusters)
account: null
timeout_min: 240         # a source run (10/10/30 cases, 5 generations) takes well under this on 4 cores
cpus_per_task: 4
mem_gb: 16
nodes: 1
tasks_per_node: 1
array_parallelism: 64    # at most this many jobs at once
setup:                   # shell lines run before each job, e.g. activating the environment
  - export MUJOCO_GL=egl
