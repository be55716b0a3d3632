# @package _global_
# experiment=smoke, Table III cell: a target task with ref=best4, replicate 1
defaults:
  - override /task: close_drawer
  - override /ref: best4
replicate: 1
export_archive: false
