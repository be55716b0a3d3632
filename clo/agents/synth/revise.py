"""Revisions of a synthesized policy's parameter block from diagnosed Train failures.

Each diagnosis has an ordered list of fixes; each fix is a step along one coordinate of the
parameter block (an offset, a tolerance, a speed, a wait). The steps are searched: a step that did
not raise Train successes is retried from the same parent at half size in the other direction,
one that did is continued (:func:`next_steps`, a pattern search whose samples are the
generations already evaluated), and a fix whose step has shrunk away gives way to the next fix
for the same diagnosis.
"""
from __future__ import annotations

from collections import Counter

import numpy as np


def _phase_index(params: dict, pred) -> list[int]:
    return [i for i, p in enumerate(params["phases"]) if pred(p)]


def _approach_direction(params: dict, i: int) -> np.ndarray:
    phases = params["phases"]
    if i == 0:
        return np.array([0.0, 0.0, -1.0])
    d = np.asarray(phases[i]["offset"]) - np.asarray(phases[i - 1]["offset"])
    n = np.linalg.norm(d)
    return d / n if n > 1e-6 else np.array([0.0, 0.0, -1.0])


def interaction_index(params: dict) -> int:
    """The phase where the robot acts on the target (the last reach before the final phase)."""
    reaches = _phase_index(params, lambda p: p["name"].startswith("reach_"))
    return reaches[-1] if reaches else max(0, len(params["phases"]) - 2)


def fix_extend_final(params: dict, n: int, scale: float = 1.0) -> str:
    final = params["phases"][-1]
    final["extend"] = round(max(0.0, final["extend"] + 0.04 * scale), 4)
    return f"{n} episode(s) finished the last phase without success: move {final['extend']:.2f} m further along it"


def fix_deeper_interaction(params: dict, n: int, scale: float = 1.0) -> str:
    i = interaction_index(params)
    p = params["phases"][i]
    p["offset"] = [round(float(x), 4) for x in np.asarray(p["offset"]) + 0.02 * scale * _approach_direction(params, i)]
    return f"{n} episode(s) finished without success: {p['name']} goes {2 * scale:.1f} cm deeper along its approach"


def fix_lower_release(params: dict, n: int, scale: float = 1.0) -> str:
    rel = _phase_index(params, lambda p: p["hold"] and p["gripper"] < 0)
    if not rel:
        return ""
    for i in (rel[-1] - 1, rel[-1]):
        params["phases"][i]["offset"][2] = round(params["phases"][i]["offset"][2] - 0.02 * scale, 4)
    return f"{n} episode(s) released without success: release {2 * scale:.1f} cm lower"


def fix_faster_final(params: dict, n: int, scale: float = 1.0) -> str:
    final = params["phases"][-1]
    final["max_speed"] = round(min(1.0, final["max_speed"] * 1.3 ** scale), 3)
    final["gain"] = round(final["gain"] * 1.2 ** scale, 3)
    return f"{n} episode(s) ran out of time in the last phase: faster ({final['max_speed']})"


def fix_lower_grasp(params: dict, n: int, scale: float = 1.0) -> str:
    grasps = _phase_index(params, lambda p: p["hold"] and p["gripper"] > 0)
    if not grasps:
        return ""
    for i in (grasps[0] - 1, grasps[0]):
        params["phases"][i]["offset"][2] = round(params["phases"][i]["offset"][2] - 0.01 * scale, 4)
    params["phases"][grasps[0] - 1]["tol"] = round(params["phases"][grasps[0] - 1]["tol"] * 0.7 ** abs(scale), 4)
    return f"{n} episode(s) closed the gripper on nothing: grasp {scale:.1f} cm lower, tighter approach"


def fix_longer_grasp(params: dict, n: int, scale: float = 1.0) -> str:
    grasps = _phase_index(params, lambda p: p["hold"] and p["gripper"] > 0)
    if not grasps:
        return ""
    params["phases"][grasps[0]]["max_steps"] = max(4, params["phases"][grasps[0]]["max_steps"] + int(round(10 * scale)))
    return f"{n} episode(s) closed the gripper on nothing: wait {int(round(10 * scale))} more steps for the grasp"


def fix_widen_search(params: dict, n: int, scale: float = 1.0) -> str:
    for t in params["targets"]:
        t["search_radius"] = round(min(0.8, t["search_radius"] * 1.3 ** scale), 3)
        if t["spec"].get("mode") == "colour":
            t["spec"]["tol"] = round(t["spec"]["tol"] * 1.3 ** scale, 2)
    return f"{n} episode(s) did not see a target: wider search"


def fix_loosen(params: dict, n: int, name: str, scale: float = 1.0) -> str:
    p = next((p for p in params["phases"] if p["name"] == name), None)
    if p is None:
        return ""
    p["tol"] = round(p["tol"] * 1.5 ** scale, 4)
    p["max_steps"] = int(p["max_steps"] * 0.7 ** scale) + 5
    return f"{n} episode(s) stuck in {name}: looser tolerance {p['tol']} m, advance after {p['max_steps']} steps"


def fix_drive_base(params: dict, n: int, scale: float = 1.0) -> str:
    """Drive the base until each waypoint is within the reach the demos showed (less a margin);
    if the policy drives already, bring waypoints 5 cm closer still."""
    facts = params.get("demo_base") or {}
    if "reach" not in facts or not facts.get("demos_driving"):
        return ""  # the demos never drove the base: driving is not a demonstrated behaviour here
    if params.get("drive"):
        params["drive"]["reach"] = round(max(0.4, params["drive"]["reach"] - 0.05 * scale), 3)
        return f"{n} episode(s) still fell short of a waypoint: drive until it is {params['drive']['reach']:.2f} m from the arm base"
    params["drive"] = drive_block(facts)
    return (f"{n} episode(s) stalled short of a waypoint beyond the arm's demonstrated reach "
            f"({facts['reach']:.2f} m): drive the base until it is within {params['drive']['reach']:.2f} m")


def drive_block(facts: dict) -> dict:
    """Drive the base until a waypoint is within the reach the demos showed, less 4 cm."""
    return {"reach": round(facts["reach"] - 0.04, 3), "forward_max": facts.get("forward_max", 0.0),
            "speed": round(float(np.clip(facts.get("speed", 0.6), 0.4, 0.8)), 3), "max_steps": 150}


FIXES = {
    "extend_final": fix_extend_final, "deeper_interaction": fix_deeper_interaction,
    "lower_release": fix_lower_release, "faster_final": fix_faster_final, "lower_grasp": fix_lower_grasp,
    "longer_grasp": fix_longer_grasp, "widen_search": fix_widen_search, "drive_base": fix_drive_base,
}


def candidate_fixes(params: dict, diagnosis: str) -> list[str]:
    if diagnosis == "final_reached_not_done":
        if _phase_index(params, lambda p: p["hold"] and p["gripper"] < 0):
            return ["lower_release", "extend_final"]
        final = params["phases"][-1]
        i = interaction_index(params)
        stroke = np.linalg.norm(np.asarray(final["offset"]) - np.asarray(params["phases"][i]["offset"]))
        # a long last stroke moves something (pull, push): go further; a short one is a retreat
        return ["extend_final", "deeper_interaction"] if stroke > 0.1 else ["deeper_interaction", "extend_final"]
    if diagnosis == "final_still_moving":
        return ["faster_final"]
    if diagnosis == "missed_grasp":
        return ["lower_grasp", "longer_grasp"]
    if diagnosis == "target_not_seen":
        return ["widen_search"]
    if diagnosis == "out_of_reach":
        return ["drive_base"]
    if diagnosis.startswith("stuck:"):
        return [f"loosen:{diagnosis[6:]}"]
    return []


def apply_fix(params: dict, fix: str, n: int, scale: float = 1.0) -> str:
    """Apply one fix id at step ``scale`` (negative: the other way); its description, or ""."""
    if fix.startswith("loosen:"):
        return fix_loosen(params, n, fix.split(":", 1)[1], scale)
    return FIXES[fix](params, n, scale)


#: the smallest step a fix is still tried at, from one parent (after halving and reversing)
MIN_STEP = 0.25


def next_steps(attempts: list[dict], parent: int, train_successes: dict[int, int]) -> dict[str, float]:
    """A pattern search over each fix's step, with Train successes as the objective.

    From ``parent``, a fix whose last step did not raise Train successes above the parent's is
    tried again at half that step in the other direction; one whose step raised them keeps going
    (its child was not chosen as the parent, so it is not taken as proven); a fix whose step has
    shrunk below ``MIN_STEP`` is exhausted (step 0). A fix that made ``parent`` itself, and raised
    Train successes doing so, continues with the same step. Fixes not listed take a unit step."""
    steps: dict[str, float] = {}
    made = next((a for a in attempts if a["generation"] == parent), None)
    if made and train_successes.get(parent, 0) > train_successes.get(made["parent"], 0):
        steps[made["fix"]] = made.get("step", 1.0)
    for a in attempts:
        if a["parent"] != parent:
            continue
        step = a.get("step", 1.0)
        better = train_successes.get(a["generation"], -1) > train_successes.get(parent, 0)
        steps[a["fix"]] = step if better else (-step / 2 if abs(step) / 2 >= MIN_STEP else 0.0)
    return steps


def revise(params: dict, diagnoses: list[str],
           steps: dict[str, float] | set[str]) -> tuple[list[str], list[str], dict[str, float]]:
    """Apply one fix per diagnosis (most frequent first), each at its step from ``steps``
    (:func:`next_steps`; a fix at step 0, or in a set of tried fixes, is passed over for the next
    one); returns (descriptions, fix ids, the step each fix took)."""
    if isinstance(steps, set):
        steps = {f: 0.0 for f in steps}
    changes, applied, taken = [], [], {}
    for diag, n in Counter(d for d in diagnoses if d not in ("success", "error")).most_common():
        options = candidate_fixes(params, diag)
        fresh = [f for f in options if steps.get(f, 1.0) != 0.0 and f not in applied]
        for fix in fresh or options[-1:]:
            step = steps.get(fix, 1.0) or 1.0
            text = apply_fix(params, fix, n, step)
            if text:
                changes.append(text + ("" if step == 1.0 else f" (step {step:+.2f} of the unit, pattern search)"))
                applied.append(fix)
                taken[fix] = step
                break
    if "error" in diagnoses:
        changes.append(f"{diagnoses.count('error')} episode(s) raised; code re-rendered from the parameter block")
    return changes, applied, taken
