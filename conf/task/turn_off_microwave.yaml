# TurnOffMicrowave (target): "Press the stop button on the microwave."; latch on at start; success: not turned_on and end effector > 0.15 m from the stop button.
name: TurnOffMicrowave
role: target
horizon: 300
