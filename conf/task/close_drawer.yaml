# CloseDrawer (target): "Close the {left,right} drawer."; drawer starts 90-100% open; success: open fraction <= 0.05.
name: CloseDrawer
role: target
horizon: 450
