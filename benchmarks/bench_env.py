"""Simulation throughput per task: env step time without camera reads against raw
``mujoco.mj_step`` on the same model (the physics limit), for robosuite's stock step path
(``KitchenEnv.fast_step = False``) and clo's fast path, measured side by side in one process
(interleaved blocks of steps, so a loaded machine slows all three alike). Also the reset time and,
with ``--episode``, a 750-step episode's drift: ms per step over the last 100 steps against the
first 100, and fast/raw over each (raw from the same states, so only clo's overhead is compared).

    python benchmarks/bench_env.py [--steps 300] [--tasks OpenDrawer ...] [--episode 750] [--profile 200]

``--profile N`` then profiles N fast-path steps of the first task (cProfile) and prints where the
time goes: the functions with the most own time, each as a share of the whole.
"""
from __future__ import annotations

import argparse
import copy
import cProfile
import pstats
import time

import mujoco
import numpy as np

from clo.sim.cases import make_case
from clo.sim.registry import TASKS, make_env
from clo.sim.spec import neutral_action

BLOCK = 25


def _env(task: str, fast: bool):
    env = make_env(task, make_case(task, "test", 0))
    env.fast_step = fast
    return env


def _time_steps(env, a, n: int) -> float:
    t = time.perf_counter()
    for _ in range(n):
        env.step_action(a)
    return time.perf_counter() - t


def bench(task: str, steps: int) -> dict:
    stock, fast = _env(task, False), _env(task, True)
    resets = []
    for i in range(3):
        t = time.perf_counter()
        fast.reset_to_case(make_case(task, "test", i))
        resets.append(time.perf_counter() - t)
        stock.reset_to_case(make_case(task, "test", i))
    m = fast.sim.model._model
    d = copy.copy(fast.sim.data._data)   # a separate MjData in the same state
    substeps = int(round(fast.control_timestep / fast.model_timestep))
    a = neutral_action()
    t_stock = t_fast = t_raw = 0.0
    for _ in range(max(1, steps // BLOCK)):
        t_stock += _time_steps(stock, a, BLOCK)
        t_fast += _time_steps(fast, a, BLOCK)
        t = time.perf_counter()
        for _ in range(BLOCK * substeps):
            mujoco.mj_step(m, d)
        t_raw += time.perf_counter() - t
    n = max(1, steps // BLOCK) * BLOCK
    return {"task": task, "stock_ms": t_stock / n * 1e3, "fast_ms": t_fast / n * 1e3,
            "raw_ms": t_raw / n * 1e3, "substeps": substeps, "reset_s_median": float(np.median(resets))}


def drift(task: str, steps: int) -> dict:
    """One ``steps``-step episode (fast path): ms per step over its first and last 100 steps, and
    fast/raw over each, raw being the same 25 ``mj_step`` calls from a copy of the state before
    each step (so that a state that costs more physics, more contacts, is not read as drift)."""
    env = _env(task, True)
    env.reset_to_case(make_case(task, "test", 0))
    m = env.sim.model._model
    substeps = int(round(env.control_timestep / env.model_timestep))
    a = neutral_action()
    times, raws = [], []
    for _ in range(steps):
        d = copy.copy(env.sim.data._data)
        t = time.perf_counter()
        for _ in range(substeps):
            mujoco.mj_step(m, d)
        raws.append(time.perf_counter() - t)
        t = time.perf_counter()
        env.step_action(a)
        times.append(time.perf_counter() - t)
    first, last = slice(0, 100), slice(-100, None)
    return {"first_ms": float(np.mean(times[first]) * 1e3), "last_ms": float(np.mean(times[last]) * 1e3),
            "first_ratio": float(np.sum(times[first]) / np.sum(raws[first])),
            "last_ratio": float(np.sum(times[last]) / np.sum(raws[last]))}


def profile(task: str, steps: int, top: int = 15) -> None:
    """Own time per function over ``steps`` fast-path steps, largest first."""
    env = _env(task, True)
    env.reset_to_case(make_case(task, "test", 0))
    a = neutral_action()
    prof = cProfile.Profile()
    prof.runcall(_time_steps, env, a, steps)
    stats = pstats.Stats(prof).stats  # (file, line, name) -> (calls, primitive, own s, cumulative s, callers)
    total = sum(v[2] for v in stats.values())
    print(f"\nprofile: {task}, {steps} fast steps, {total / steps * 1e3:.2f} ms per step under cProfile")
    for (file, line, name), v in sorted(stats.items(), key=lambda kv: -kv[1][2])[:top]:
        where = f"{file.rsplit('site-packages/', 1)[-1]}:{line}" if line else file
        print(f"{v[2] / total:6.1%} {v[0] / steps:7.1f} calls/step  {name}  ({where})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--tasks", nargs="*", default=list(TASKS))
    ap.add_argument("--episode", type=int, default=0, help="also time one episode this long (0: skip)")
    ap.add_argument("--profile", type=int, default=0, help="then profile this many fast steps of the first task")
    args = ap.parse_args()
    print(f"{'task':28s} {'stock ms':>9s} {'fast ms':>8s} {'mj_step x25 ms':>15s} {'stock/raw':>10s} "
          f"{'fast/raw':>9s} {'reset s':>8s}"
          + (f" {'first100 ms':>12s} {'last100 ms':>11s} {'first/raw':>10s} {'last/raw':>9s}" if args.episode else ""))
    for task in args.tasks:
        r = bench(task, args.steps)
        line = (f"{r['task']:28s} {r['stock_ms']:9.2f} {r['fast_ms']:8.2f} {r['raw_ms']:15.2f} "
                f"{r['stock_ms'] / r['raw_ms']:10.2f} {r['fast_ms'] / r['raw_ms']:9.2f} {r['reset_s_median']:8.2f}")
        if args.episode:
            d = drift(task, args.episode)
            line += f" {d['first_ms']:12.2f} {d['last_ms']:11.2f} {d['first_ratio']:10.2f} {d['last_ratio']:9.2f}"
        print(line, flush=True)
    if args.profile:
        profile(args.tasks[0], args.profile)


if __name__ == "__main__":
    main()
