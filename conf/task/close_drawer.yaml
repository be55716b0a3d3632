# CloseDrawer (target): "Close the {left,right} drawer."; drawer starts 90-100% open; success: open fraction <= 0.05.
_target_: clo.sim.tasks.cabinet_tasks.CloseDrawer
name: CloseDrawer
role: target
horizon: 450
