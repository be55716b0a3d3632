# The paper's observation ablation: generations 1-3.
name: ablation
generations: 3
error_repairs: 1
wall_clock_s: 1800
api_calls: 80
cost_usd: 20.0
