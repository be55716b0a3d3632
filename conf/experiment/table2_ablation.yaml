# @package _global_
# Table II: the four source tasks x five observation conditions; 5/5/10 cases, 3 generations.
#   clo -m experiment=table2_ablation      (add model=... [agent=...]: that writer's own job folders)
defaults:
  - override /split: ablation
  - override /budget: ablation
  - override /ref: none

experiment: table2_ablation
split:
  family: report   # the report case family (never used by development or tests)
export_archive: false   # the archives come from table1_source

hydra:
  sweep:
    dir: outputs/multirun/table2_ablation
  sweeper:
    params:
      task: turn_off_sink_faucet,open_drawer,pick_place_counter_to_sink,turn_on_microwave
      obs: rgb_only,no_3d,no_geom,no_contact,full
