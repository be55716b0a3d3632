# Score a given policy package: clo method=evaluate policy=DIR [split_name=train|val|test]
name: evaluate
evaluate_all_generations_on_test: false
