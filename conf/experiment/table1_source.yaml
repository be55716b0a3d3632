# @package _global_
# Table I and Fig. 3: the four source tasks under the source protocol (10/10/30, 5 generations).
# Table I and Fig. 3: the four source tasks, 10 demos/Train, 10 Validation, 30 Test, 5 generations,
# Full observations, no reference. Its model=synth runs export initial4/ and best4/ for Table III;
# its model=replay runs are Table I's probe row (open-loop replay of the nearest demo).
#   clo -m experiment=table1_source        (rerun the same command to resume)
#   clo -m experiment=table1_source model=openai model.model=openai/gpt-4.1   (an LLM instead of synth,replay:
#     its own job folders <n>_<writer>_..., its own archive versions <archive_root>/<writer>/r<replicate>)
defaults:
  - override /split: source
  - override /budget: source
  - override /obs: full
  - override /ref: none

experiment: table1_source
split:
  family: report   # the report case family (never used by development or tests)

hydra:
  sweep:
    dir: outputs/multirun/table1_source
  sweeper:
    params:
      model: synth,replay   # replay: the nearest-demo open-loop probe (its own Table I row; never archived)
      task: turn_off_sink_faucet,open_drawer,pick_place_counter_to_sink,turn_on_microwave
      replicate: 0,1,2   # each its own cases and its own archive version (read by table3_transfer's replicate)
