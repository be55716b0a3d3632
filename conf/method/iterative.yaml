# The paper's method: generate, evaluate on Train/Validation, improve; select by Validation; Test.
name: iterative
evaluate_all_generations_on_test: true
