# @package _global_
# Table III: nine target tasks x {none, initial4, best4} x 3 replicates (transfer protocol).
# Table III: nine target tasks x {none, initial4, best4} x 3 replicates; 5 demos and Train
# rollouts, no Validation, 10 Test cases shared by the conditions of a replicate; initial + 1 improvement + error repair.
# Reads the archives that `clo -m experiment=table1_source` writes (built first if missing).
#   clo -m experiment=table3_transfer      (add model=... [agent=...]: replicate r reads that writer's
#     archive version r, <archive_root>/<writer>/r<r>, which its table1_source run wrote)
defaults:
  - override /split: transfer
  - override /budget: transfer
  - override /obs: full

experiment: table3_transfer
split:
  family: report   # the report case family (never used by development or tests)
export_archive: false
# replicate r draws its own cases and reads archive version r (table1_source's replicate r); within a
# replicate, a reference condition whose package is byte-identical to another's shares its episodes
runtime:
  episode_cache: ${hydra:sweep.dir}/episode_cache

hydra:
  sweep:
    dir: outputs/multirun/table3_transfer
  sweeper:
    params:
      task: turn_on_sink_faucet,pick_place_sink_to_counter,close_drawer,turn_off_microwave,open_microwave,pick_place_counter_to_cabinet,open_cabinet,turn_on_stove,coffee_setup_mug
      ref: none,initial4,best4
      replicate: 0,1,2
