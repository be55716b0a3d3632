# TurnOffMicrowave (target): "Press the stop button on the microwave."
# Latch on at start; success: not turned_on and end effector > 0.15 m from the stop button.
_target_: clo.sim.tasks.microwave_tasks.TurnOffMicrowave
name: TurnOffMicrowave
role: target
horizon: 300
