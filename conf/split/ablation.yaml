# The paper's observation ablation: 5 Train, 5 Validation, 10 Test.
name: ablation
train: 5
val: 5
test: 10
