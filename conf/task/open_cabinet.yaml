# OpenCabinet (target): "Open the cabinet door." / "Open the cabinet doors." (single or double door)
# Success: is_open(0.90) for every door joint.
_target_: clo.sim.tasks.cabinet_tasks.OpenCabinet
name: OpenCabinet
role: target
horizon: 1050
