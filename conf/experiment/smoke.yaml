# @package _global_
# Everything tiny, for CI: clo -m experiment=smoke
defaults:
  - override /split: quick
  - override /budget: quick

experiment: smoke
split:
  train: 2
  val: 2
  test: 2
budget:
  generations: 2

hydra:
  sweeper:
    params:
      obs: full,rgb_only
