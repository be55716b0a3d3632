# TurnOffSinkFaucet (source): "Turn off the sink faucet."
# Success: not water_on, water_on = 0.40 < (handle q mod 2pi) < pi.
_target_: clo.sim.tasks.sink_tasks.TurnOffSinkFaucet
name: TurnOffSinkFaucet
role: source
horizon: 300
