# clo: the root config. Every group below has a folder in conf/; see README.md.
defaults:
  - clo_schema
  - task: open_drawer
  - obs: full
  - split: quick
  - budget: quick
  - ref: none
  - agent: synth    # the model option selects its agent (conf/model/*.yaml)
  - model: synth
  - method: iterative
  - _self_
  - experiment: null   # a preset: clo -m experiment=NAME (conf/experiment/)
  - override hydra/help: clo         # clo --help: the groups and options of conf/
  - override hydra/job_logging: clo  # rich console handler, and the job log clo.log

experiment: default
replicate: 0
seed: 0

hydra:
  callbacks:
    archive:
      _target_: clo.archive.sweep_callback.ArchiveCallback
  job:
    name: clo   # the job log is clo.log in the run directory
    chdir: false
  run:
    dir: outputs/runs/${now:%Y-%m-%d}_${now:%H-%M-%S}_${task.name}_${obs.option}_${ref.name}_r${replicate}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}_${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${task.name}_${obs.option}_${ref.name}_r${replicate}
