# RGB and robot state only: no metric 3-D, geometry or contact (clo/obs/schema.py ABLATIONS).
option: rgb_only
height: 128
width: 128
shadows: false
reflections: false
