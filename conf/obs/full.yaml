# Observation condition 'full' (see clo/obs/schema.py ABLATIONS for the groups it removes).
option: full
height: 128
width: 128
shadows: false
reflections: false
