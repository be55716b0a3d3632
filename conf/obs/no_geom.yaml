# Full less the ground-truth geometry group (geom ids; clo/obs/schema.py ABLATIONS).
option: no_geom
height: 128
width: 128
shadows: false
reflections: false
