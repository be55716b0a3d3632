# CloseDrawer (target): "Close the {left,right} drawer."
# Drawer starts 27-100% open, base 0-0.20 m farther off than OpenDrawer's;
# success: open fraction <= 0.05.
_target_: clo.sim.tasks.cabinet_tasks.CloseDrawer
name: CloseDrawer
role: target
horizon: 450
