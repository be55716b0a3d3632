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

experiment: default
replicate: 0
seed: 0

hydra:
  callbacks:
    archive:
      _target_: clo.archive.sweep_callback.ArchiveCallback
  job:
    chdir: false
  run:
    dir: outputs/runs/${now:%Y-%m-%d}_${now:%H-%M-%S}_${task.name}_${obs.option}_${ref.name}_r${replicate}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}_${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${task.name}_${obs.option}_${ref.name}_r${replicate}
