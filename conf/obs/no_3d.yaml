# Full less the metric 3-D group (depth and point map; clo/obs/schema.py ABLATIONS).
option: no_3d
height: 128
width: 128
shadows: false
reflections: false
