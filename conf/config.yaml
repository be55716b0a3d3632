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
dry_run: false   # true: print the plan (runs, agent sessions, most API calls and USD) and exit
budget:
  sweep_ledger: ${clo.sweep_ledger:}   # what the sweep's jobs spent (budget.sweep_cost_usd)

hydra:
  callbacks:
    plan:       # prints the plan before any job starts; dry_run=true exits there
      _target_: clo.job.plan.PlanCallback
    archive:
      _target_: clo.archive.sweep_callback.ArchiveCallback
  job:
    name: clo   # the job log is clo.log in the run directory
    chdir: false
  run:
    dir: outputs/runs/${now:%Y-%m-%d}_${now:%H-%M-%S}_${clo.writer:}_${task.name}_${obs.option}_${ref.name}_r${replicate}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}_${now:%H-%M-%S}
    # the writer (model and agent, as archive versions): another model's runs get their own folders
    subdir: ${hydra.job.num}_${clo.writer:}_${task.name}_${obs.option}_${ref.name}_r${replicate}
