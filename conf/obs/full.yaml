# Full observations: every group (RGB, robot state, contact, metric 3-D, ground-truth geometry).
option: full
height: 128
width: 128
shadows: false
reflections: false
