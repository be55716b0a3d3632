# TurnOnStove (target): "Turn on the {front left,...} burner of the stove."
# Success: the target knob satisfies 0.35 <= abs(q mod 2pi) <= 2pi - 0.35.
_target_: clo.sim.tasks.stove_coffee_tasks.TurnOnStove
name: TurnOnStove
role: target
horizon: 450
