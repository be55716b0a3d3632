# Default: three generations (initial synthesis + two improvements).
name: quick
generations: 3
error_repairs: 1
wall_clock_s: 600
api_calls: 20
cost_usd: 2.0
