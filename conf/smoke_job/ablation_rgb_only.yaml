# @package _global_
# experiment=smoke, Table II cell: a source task under rgb_only (its Full run is the archive build)
defaults:
  - override /task: open_drawer
  - override /obs: rgb_only
