# PickPlaceCounterToCabinet (target): "Pick the {obj} from the counter and place it in the cabinet."
# Doors already 90-100% open; success: obj_inside_of(obj, shelf, full) and gripper_obj_far.
_target_: clo.sim.tasks.cabinet_tasks.PickPlaceCounterToCabinet
name: PickPlaceCounterToCabinet
role: target
horizon: 750
