# TurnOnSinkFaucet (target): "Turn on the sink faucet."
# Success: water_on, water_on = 0.40 < (handle q mod 2pi) < pi.
_target_: clo.sim.tasks.sink_tasks.TurnOnSinkFaucet
name: TurnOnSinkFaucet
role: target
horizon: 600
