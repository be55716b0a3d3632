"""The observation schema: groups, fields, ablations and the interface text given to agents.

One table (``FIELDS``) drives what the runtime sends, what an ablation removes, what the policy
sees as present or absent, and the ``interface.md`` an agent reads, so they cannot disagree.
"""
from __future__ import annotations

from dataclasses import dataclass

from clo.sim.spec import ACTION_DIM, ACTION_LAYOUT, CONTROL_FREQ, POLICY_CAMERAS

GROUPS = {
    "always": "Instruction, step index, action history, camera intrinsics and camera-to-world transforms.",
    "robot_state": "Joint positions/velocities, world-frame end-effector pose, gripper, torso and base joints, controller-frame pose.",
    "contact": "Binary external contact for the robot, the gripper and each finger (no forces, no ids).",
    "rgb": "Colour images of the three policy cameras.",
    "metric_3d": "Metric depth (m) and a world-frame point map aligned pixel by pixel.",
    "gt_geom": "Per-pixel MuJoCo geom ids and a table id -> geom name, instance name, class, part.",
}

# obs option -> groups removed (the paper's Table II conditions)
ABLATIONS = {
    "full": (),
    "no_3d": ("metric_3d",),
    "no_geom": ("gt_geom",),
    "no_contact": ("contact",),
    "rgb_only": ("metric_3d", "gt_geom", "contact"),
}


@dataclass(frozen=True)
class Field:
    name: str
    group: str
    shape: str
    dtype: str
    doc: str
    lazy: bool = False  # rendered on first read within a step


def _camera_fields(cam: str) -> list[Field]:
    return [
        Field(f"{cam}_image", "rgb", "(H, W, 3)", "uint8", f"RGB image of {cam}, upright (row 0 is the top).", True),
        Field(f"{cam}_depth", "metric_3d", "(H, W)", "float32", f"Metric depth along the optical axis of {cam}, metres.", True),
        Field(f"{cam}_points", "metric_3d", "(H, W, 3)", "float32", f"World-frame 3D point of each pixel of {cam}, metres.", True),
        Field(f"{cam}_segmentation", "gt_geom", "(H, W)", "int32", f"MuJoCo geom id per pixel of {cam}; -1 for background.", True),
    ]


FIELDS: list[Field] = [
    Field("instruction", "always", "str", "str", "The task instruction."),
    Field("step", "always", "()", "int", "Control step index (0 at reset)."),
    Field("action_history", "always", "(k, 12)", "float64", "The last k <= 10 actions sent, oldest first."),
    Field("camera_names", "always", "list[str]", "str", "Names of the policy cameras."),
    Field("camera_intrinsics", "always", "(n_cams, 3, 3)", "float64", "Pinhole intrinsics K per camera (OpenCV convention, pixels)."),
    Field("camera_extrinsics", "always", "(n_cams, 4, 4)", "float64", "Camera-to-world transforms per camera (OpenCV: x right, y down, z forward)."),
    Field("robot0_joint_pos", "robot_state", "(7,)", "float64", "Arm joint positions, rad."),
    Field("robot0_joint_vel", "robot_state", "(7,)", "float64", "Arm joint velocities, rad/s."),
    Field("robot0_eef_pos", "robot_state", "(3,)", "float64", "World-frame end-effector (grip site) position, m."),
    Field("robot0_eef_quat", "robot_state", "(4,)", "float64", "World-frame end-effector orientation, quaternion (x, y, z, w)."),
    Field("robot0_gripper_qpos", "robot_state", "(2,)", "float64", "Finger joint positions, m (about +-0.04 open, 0 closed)."),
    Field("robot0_gripper_qvel", "robot_state", "(2,)", "float64", "Finger joint velocities."),
    Field("robot0_base_pos", "robot_state", "(3,)", "float64", "World-frame position of the arm base (the controller frame), m."),
    Field("robot0_base_quat", "robot_state", "(4,)", "float64", "World-frame orientation of the arm base, quaternion (x, y, z, w)."),
    Field("robot0_base_to_eef_pos", "robot_state", "(3,)", "float64", "End-effector position in the controller (arm base) frame, m."),
    Field("robot0_base_to_eef_quat", "robot_state", "(4,)", "float64", "End-effector orientation in the controller frame, (x, y, z, w)."),
    Field("robot0_torso_qpos", "robot_state", "(1,)", "float64", "Torso lift joint, m."),
    Field("robot0_mobile_base_qpos", "robot_state", "(3,)", "float64", "Mobile base joints (forward m, side m, yaw rad) relative to the start."),
    Field("contact_robot", "contact", "()", "bool", "Any robot geom touches a non-robot geom."),
    Field("contact_gripper", "contact", "()", "bool", "Any gripper geom touches a non-robot geom."),
    Field("contact_left_finger", "contact", "()", "bool", "The left finger touches a non-robot geom."),
    Field("contact_right_finger", "contact", "()", "bool", "The right finger touches a non-robot geom."),
    Field("geom_table", "gt_geom", "list[dict]", "json", "Rows {id, geom, instance, class, part} for every geom id in the segmentation."),
] + [f for cam in POLICY_CAMERAS for f in _camera_fields(cam)]

FIELD_BY_NAME = {f.name: f for f in FIELDS}


def check_obs_option(option: str) -> None:
    if option not in ABLATIONS:
        raise ValueError(f"unknown obs option {option!r}; choose one of {sorted(ABLATIONS)}")


def present_fields(option: str) -> list[Field]:
    check_obs_option(option)
    removed = set(ABLATIONS[option])
    return [f for f in FIELDS if f.group not in removed]


def absent_messages(option: str) -> dict[str, str]:
    """Removed field -> the error text a policy sees when it reads it."""
    check_obs_option(option)
    removed = set(ABLATIONS[option])
    out = {}
    for f in FIELDS:
        if f.group in removed:
            have = [o for o, groups in ABLATIONS.items() if f.group not in groups]
            out[f.name] = (f"field {f.name!r} is not available under obs={option}: the {f.group} group is "
                           f"removed by this ablation; it exists under obs={'|'.join(have)}")
    return out


def interface_dict(option: str, task: str, instruction: str, horizon: int, height: int, width: int) -> dict:
    """The JSON-able interface handed to ``Policy.__init__``."""
    present = present_fields(option)
    return {
        "task": task, "instruction": instruction, "horizon": horizon, "obs_option": option,
        "action_dim": ACTION_DIM, "action_layout": [list(x) for x in ACTION_LAYOUT], "control_freq": CONTROL_FREQ,
        "cameras": list(POLICY_CAMERAS), "image_height": height, "image_width": width,
        "groups": sorted({f.group for f in present}),
        "fields": {f.name: {"group": f.group, "shape": f.shape, "dtype": f.dtype} for f in present},
        "removed_fields": sorted(absent_messages(option)),
    }


def interface_markdown(option: str, task: str, instruction: str, horizon: int, height: int, width: int) -> str:
    present = present_fields(option)
    removed = ABLATIONS[option]
    lines = [
        f"# Policy interface: {task} (obs={option})", "",
        f"Instruction: {instruction}", f"Horizon: {horizon} control steps at 20 Hz. "
        "The episode ends at the first step where the task succeeds, or at the horizon.", "",
        "## Policy package", "",
        "Write `policy.py` defining `class Policy` with `__init__(self, interface)` (a dict: action layout, "
        "cameras, fields), `reset(self, obs)` (called once per episode; reset internal state here) and "
        "`act(self, obs) -> numpy array of shape (12,)` in [-1, 1]. The policy runs in a sandbox with numpy "
        "only, no network, no simulator; an exception, timeout or bad action fails the episode. "
        "Setting `self.phase` (a short string) reports the current phase in the Train feedback.", "",
        "## Action (12-D)", "",
    ]
    lines += [f"- `[{idx}]` {doc}" for idx, doc in ACTION_LAYOUT]
    lines += ["", f"## Observation groups present ({', '.join(sorted({f.group for f in present}))})", ""]
    if removed:
        lines += [f"Removed under obs={option}: {', '.join(removed)}. Reading a removed field raises "
                  "`ObservationFieldRemoved` (a KeyError).", ""]
    lines += [f"Images are {height}x{width}. Camera fields are rendered only when read (each read of a camera "
              "field costs ~10-30 ms of rendering, once per step); read them only when needed.", "",
              "| field | group | shape | dtype | meaning |", "|---|---|---|---|---|"]
    lines += [f"| `{f.name}` | {f.group} | {f.shape} | {f.dtype} | {f.doc} |" for f in present]
    return "\n".join(lines) + "\n"
