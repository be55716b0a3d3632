# Score a given policy package: clo method=evaluate policy=DIR [split_name=train|val|test]
# Schema and implementation: clo.config.EvaluateMethodConfig (its _target_ runs it).
defaults:
  - evaluate_schema
  - _self_
