# @package _global_
# experiment=smoke, Table III cell: a target task with ref=initial4, replicate 0
defaults:
  - override /task: close_drawer
  - override /ref: initial4
replicate: 0
export_archive: false
