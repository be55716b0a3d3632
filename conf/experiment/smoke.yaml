# @package _global_
# Every table and the figure from tiny runs, for CI (about 10 min on 2 cores).
# Everything tiny, for CI, and yet every table and the figure:
#   clo -m experiment=smoke && python -m multirun_analysis outputs/multirun/smoke
# Jobs (conf/smoke_job/): OpenDrawer under rgb_only (Table II), then CloseDrawer with
# ref=none/initial4/best4 x replicates 0,1 (Table III). The first job that reads an archive first
# runs the four source tasks (Full, no references) into archives/builds/ of the sweep directory:
# those runs are Table I and the Full row of Table II.
defaults:
  - override /split: quick
  - override /budget: quick

experiment: smoke
# inside the sweep directory, wherever hydra.sweep.dir puts it
archive_root: ${hydra:sweep.dir}/archives
split:
  train: 2
  val: 2
  test: 2
budget:
  generations: 2

hydra:
  sweep:
    dir: outputs/multirun/smoke
  sweeper:
    params:
      +smoke_job: ablation_rgb_only,transfer_none_r0,transfer_none_r1,transfer_initial4_r0,transfer_initial4_r1,transfer_best4_r0,transfer_best4_r1
