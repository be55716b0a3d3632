"""Simulation throughput per task: env steps/s without camera reads, reset time, and raw
``mujoco.mj_step`` throughput on the same model (the physics limit). Prints numbers only.

    python benchmarks/bench_env.py [--steps 300] [--tasks OpenDrawer ...]
"""
from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from clo.sim.cases import make_case
from clo.sim.spec import neutral_action
from clo.sim.registry import TASKS, make_env


def bench(task: str, steps: int) -> dict:
    env = make_env(task, make_case(task, "test", 0))
    resets = []
    for i in range(3):
        t = time.perf_counter()
        env.reset_to_case(make_case(task, "test", i))
        resets.append(time.perf_counter() - t)
    a = neutral_action()
    t = time.perf_counter()
    for _ in range(steps):
        env.step_action(a)
    env_s = (time.perf_counter() - t) / steps
    m, d = env.sim.model._model, env.sim.data._data
    substeps = int(round(env.control_timestep / env.model_timestep))
    t = time.perf_counter()
    for _ in range(steps * substeps):
        mujoco.mj_step(m, d)
    raw = (time.perf_counter() - t) / steps
    return {"task": task, "env_step_ms": env_s * 1e3, "env_steps_per_s": 1 / env_s,
            "physics_only_ms_per_control_step": raw * 1e3, "substeps": substeps,
            "reset_s_median": float(np.median(resets))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--tasks", nargs="*", default=sorted(TASKS))
    args = ap.parse_args()
    print(f"{'task':28s} {'env step ms':>11s} {'steps/s':>8s} {'mj_step x25 ms':>15s} {'reset s':>8s}")
    for task in args.tasks:
        r = bench(task, args.steps)
        print(f"{r['task']:28s} {r['env_step_ms']:11.2f} {r['env_steps_per_s']:8.1f} "
              f"{r['physics_only_ms_per_control_step']:15.2f} {r['reset_s_median']:8.2f}")


if __name__ == "__main__":
    main()
