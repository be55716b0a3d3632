# The paper's transfer protocol: initial policy + one improvement, plus one error-triggered repair.
name: transfer
generations: 2
error_repairs: 1
wall_clock_s: 1800
api_calls: 80
cost_usd: 20.0
