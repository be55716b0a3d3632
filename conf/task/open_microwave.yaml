# OpenMicrowave (target): "Open the microwave door."; success: is_open(0.90), normalised door joint >= 0.90.
name: OpenMicrowave
role: target
horizon: 600
