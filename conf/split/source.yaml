# The paper's source protocol: 10 demos = 10 Train cases, 10 Validation, 30 Test.
name: source
train: 10
val: 10
test: 30
