# TurnOnSinkFaucet (target): "Turn on the sink faucet."; success: water_on, water_on = 0.40 < (handle q mod 2pi) < pi.
name: TurnOnSinkFaucet
role: target
horizon: 600
