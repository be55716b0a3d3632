# Observation condition 'no_contact' (see clo/obs/schema.py ABLATIONS for the groups it removes).
option: no_contact
height: 128
width: 128
shadows: false
reflections: false
