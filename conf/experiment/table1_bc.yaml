# @package _global_
# Table I's measured BC-Transformer row: robomimic's BC-Transformer per source task.
# Table I's measured "BC-Transformer-10 (measured, robomimic)" row: robomimic's BC-Transformer
# trained per source task on the same 10 Train demos as table1_source's runs (same case family and
# replicate, so the same cases), evaluated on the same 30 Test cases. CPU schedule (conf/method/bc.yaml);
# add method=bc_robocasa on a GPU. Needs pip install -e '.[bc]'.
#   clo -m experiment=table1_bc            (rerun the same command to resume; training resumes per epoch)
#   python -m multirun_analysis outputs/multirun/table1_source outputs/multirun/table1_bc
defaults:
  - override /split: source
  - override /obs: full
  - override /ref: none
  - override /method: bc

experiment: table1_bc
split:
  family: report   # the report case family (never used by development or tests)

hydra:
  sweep:
    dir: outputs/multirun/table1_bc
  sweeper:
    params:
      task: turn_off_sink_faucet,open_drawer,pick_place_counter_to_sink,turn_on_microwave
      replicate: 0
