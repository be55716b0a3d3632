# OpenDrawer (source): "Open the {left,right} drawer."
# Success: open fraction >= 0.95.
_target_: clo.sim.tasks.open_drawer.OpenDrawer
name: OpenDrawer
role: source
horizon: 750
