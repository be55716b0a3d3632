# OpenDrawer (source): "Open the {left,right} drawer."; success: open fraction >= 0.95.
name: OpenDrawer
role: source
horizon: 750
