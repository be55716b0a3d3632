# OpenMicrowave (target): "Open the microwave door."
# Success: is_open(0.90), normalised door joint >= 0.90.
_target_: clo.sim.tasks.microwave_tasks.OpenMicrowave
name: OpenMicrowave
role: target
horizon: 600
