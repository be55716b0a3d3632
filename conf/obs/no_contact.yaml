# Full less the contact group (binary contacts; clo/obs/schema.py ABLATIONS).
option: no_contact
height: 128
width: 128
shadows: false
reflections: false
