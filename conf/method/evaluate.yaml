# Score a given policy package: clo method=evaluate policy=DIR [split_name=train|val|test]
# [case_ids=[200003]] (only those cases of the split; runtime.video=true writes their videos)
# Schema and implementation: clo.config.EvaluateMethodConfig (its _target_ runs it).
defaults:
  - evaluate_schema
  - _self_
