"""Pick experts on dev cases and on forced object yaws (issue 16, "Objects").

``python tools/pick_check.py TASK [--cases 20-39] [--forced CATEGORY,...] [--yaws 0,45,90,135]``
runs the scripted expert of a pick task on dev-family Train cases (seed_base 0) and prints one
JSON line per episode and a summary. With ``--forced``, each case's target object is replaced by
the named category (drawn with the case's own layout rng, same place) at each forced yaw (deg,
relative to the fixture), one case per (category, yaw) pair.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from clo.sim.cases import make_case
from clo.sim.objects import sample_object
from clo.sim.registry import get_task, make_env

TARGETS = {"PickPlaceCounterToSink": "obj", "PickPlaceSinkToCounter": "obj",
           "PickPlaceCounterToCabinet": "obj", "CoffeeSetupMug": "obj_mug"}


def force_target(env, name: str, category: str | None, yaw_deg: float | None) -> None:
    """Wrap the env's layout sampling so the target becomes ``category`` at ``yaw_deg``."""
    sample = type(env).sample_layout

    def forced(rng):
        lay = sample(env, rng)
        i = [o.name for o in lay.objects].index(name)
        old = lay.objects[i]
        new = old
        if category is not None:
            new = sample_object(np.random.default_rng(0), category, name=name, pos=old.pos)
            new.pos[2] = old.pos[2] - old.half_height + new.half_height
            if new.handle is not None and old.handle is not None:
                new.handle = old.handle   # a task's fixed handle angle (CoffeeSetupMug)
        if yaw_deg is not None:
            new.yaw = float(np.radians(yaw_deg))
        lay.objects[i] = new
        return lay

    env.sample_layout = forced


def run(env, task: str, case) -> dict:
    from clo.demos.experts import make_expert

    t0 = time.time()
    env.reset_to_case(case)
    expert = make_expert(env)
    horizon = get_task(task).horizon
    for step in range(horizon):
        if env.step_action(np.clip(expert.act(), -1, 1)):
            return {"ok": True, "steps": step + 1, "phase": expert.phase, "s": round(time.time() - t0, 1)}
    return {"ok": False, "steps": horizon, "phase": expert.phase, "s": round(time.time() - t0, 1)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("task")
    ap.add_argument("--cases", default="20-39")
    ap.add_argument("--forced", default="")
    ap.add_argument("--yaws", default="0,45,90,135")
    a = ap.parse_args()
    lo, hi = map(int, a.cases.split("-"))
    env = make_env(a.task, make_case(a.task, "train", lo))
    name = TARGETS[a.task]
    jobs = [(i, None, None) for i in range(lo, hi + 1)] if not a.forced else [
        (lo + k, c, float(y)) for k, (c, y) in enumerate(
            (c, y) for c in a.forced.split(",") for y in a.yaws.split(","))]
    wins = 0
    for i, cat, yaw in jobs:
        force_target(env, name, cat, yaw)
        res = run(env, a.task, make_case(a.task, "train", i))
        spec = next(o for o in env.layout.objects if o.name == name)
        wins += res["ok"]
        print(json.dumps({"case": i, "category": spec.category, "yaw_deg": round(float(np.degrees(spec.yaw))),
                          "handle_deg": None if spec.handle is None else round(float(np.degrees(spec.handle))),
                          **res}), flush=True)
    print(json.dumps({"task": a.task, "success": wins, "of": len(jobs)}), flush=True)


if __name__ == "__main__":
    main()
