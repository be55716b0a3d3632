# The paper's source protocol: evaluate and improve until generation five.
name: source
generations: 5
error_repairs: 1
wall_clock_s: 1800
api_calls: 80
cost_usd: 20.0
