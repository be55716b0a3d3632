# Observation condition 'rgb_only' (see clo/obs/schema.py ABLATIONS for the groups it removes).
option: rgb_only
height: 128
width: 128
shadows: false
reflections: false
