"""Success predicates shared by the task families, as pure functions of numbers (tests call them).

RoboCasa's tasks end with the gripper clear of what it handled: ``gripper_obj_far`` (end effector
more than 0.25 m from the object's body position) and its button variant (0.15 m from a button).
Articulated fixtures (drawers, doors, the microwave door) are judged by RoboCasa's normalised joint
value, :func:`joint_norm`.
"""
from __future__ import annotations

import numpy as np

GRIPPER_FAR = 0.25      # gripper_obj_far threshold (m)
BUTTON_FAR_TH = 0.15    # gripper_button_far threshold (m)


def distance(a, b) -> float:
    """Euclidean distance between two points."""
    return float(np.linalg.norm(np.asarray(a, float) - np.asarray(b, float)))


def gripper_obj_far(eef, obj_pos, th: float = GRIPPER_FAR) -> bool:
    """RoboCasa: distance from the end-effector site to the object's body position > th."""
    return distance(eef, obj_pos) > th


def all_far(distances, th: float = BUTTON_FAR_TH) -> bool:
    """Every distance (one or several, e.g. end effector to each start button) > th."""
    return bool(np.all(np.atleast_1d(np.asarray(distances, float)) > th))


def joint_norm(q: float, qmin: float, qmax: float) -> float:
    """RoboCasa's joint normalisation: (q - qmin)/(qmax - qmin), and 1 - that where qmin < 0."""
    norm = (float(q) - qmin) / (qmax - qmin)
    if qmin < 0:
        norm = 1.0 - norm
    return float(np.clip(norm, 0.0, 1.0))
