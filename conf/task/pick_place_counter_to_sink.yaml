# PickPlaceCounterToSink (source): "Pick the {obj} from the counter and place it in the sink."
# Success: obj_inside_of(obj, basin, partial) and gripper_obj_far(obj, 0.25).
_target_: clo.sim.tasks.sink_tasks.PickPlaceCounterToSink
name: PickPlaceCounterToSink
role: source
horizon: 600
