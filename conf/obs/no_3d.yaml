# Observation condition 'no_3d' (see clo/obs/schema.py ABLATIONS for the groups it removes).
option: no_3d
height: 128
width: 128
shadows: false
reflections: false
