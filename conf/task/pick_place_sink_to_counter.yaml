# PickPlaceSinkToCounter (target): "Pick the {obj} from the sink and place it on the {container} located on the counter."
# Success: check_obj_in_receptacle(obj, container), container touches the counter,
# gripper_obj_far(obj, 0.25).
_target_: clo.sim.tasks.sink_tasks.PickPlaceSinkToCounter
name: PickPlaceSinkToCounter
role: target
horizon: 900
