# The paper's transfer protocol: 5 demos / Train rollouts, no target Validation, 10 shared Test cases.
name: transfer
train: 5
val: 0
test: 10
