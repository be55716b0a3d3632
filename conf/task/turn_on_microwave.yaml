# TurnOnMicrowave (source): "Press the start button on the microwave."
# Success: turned_on latch and end effector > 0.15 m from the start button.
_target_: clo.sim.tasks.microwave_tasks.TurnOnMicrowave
name: TurnOnMicrowave
role: source
horizon: 450
