# @package _global_
# Table III: nine target tasks x {none, initial4, best4} x 3 replicates; 5 demos and Train
# rollouts, no Validation, 10 shared Test cases; initial + 1 improvement + error repair.
# Reads the archives that `clo -m experiment=table1_source` writes (built first if missing).
#   clo -m experiment=table3_transfer
defaults:
  - override /split: transfer
  - override /budget: transfer
  - override /obs: full

experiment: table3_transfer
export_archive: false
# synth under Full is deterministic and its replicates write byte-identical packages; this shares
# their episodes (and those of a reference condition that changed nothing) instead of re-simulating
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
