# The paper's method: generate, evaluate on Train/Validation, improve; select by Validation; Test.
# Schema and implementation: clo.config.IterativeMethodConfig (its _target_ runs it).
defaults:
  - iterative_schema
  - _self_
