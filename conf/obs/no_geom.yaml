# Observation condition 'no_geom' (see clo/obs/schema.py ABLATIONS for the groups it removes).
option: no_geom
height: 128
width: 128
shadows: false
reflections: false
