"""Per-step IPC overhead and start-up time of the sandboxed policy process.

    /work/venv/bin/python benchmarks/bench_runtime_ipc.py [--steps 2000] [--starts 10]

For a state-only policy (eager fields: 8 small float arrays + step + instruction) it prints the
time per ``act()`` round trip through the sandbox for every backend that works here, next to
a direct in-process call of the same policy on the same Observation object, and the start-up
(spawn -> ``Policy(interface)`` built) and close times of a PolicyProcess. Also one step that
reads a lazy 256x256x3 image. Numbers only, no assertions.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from clo.obs.observation import Observation
from clo.runtime.backends import available_backends
from clo.runtime.policy_process import PolicyProcess
from clo.runtime.sandbox import SandboxConfig

POLICY = textwrap.dedent("""
    import numpy as np
    class Policy:
        def __init__(self, interface):
            self.k = 0.5
        def reset(self, obs):
            self.t = 0
        def act(self, obs):
            self.t += 1
            a = np.zeros(12)
            a[:3] = np.clip((obs["object_pos"] - obs["robot0_eef_pos"]) * 5.0, -1, 1)
            a[6] = 1.0 if obs["robot0_gripper_qpos"][0] > 0.02 else -1.0
            if obs.get("read_image"):
                a[7] = obs["robot0_agentview_left_image"].mean() / 255.0
            return a
""")

SIZES = {"robot0_joint_pos": 7, "robot0_joint_vel": 7, "robot0_eef_pos": 3,
         "robot0_eef_quat": 4, "object_pos": 3, "object_quat": 4, "robot0_gripper_qpos": 2,
         "robot0_contact": 1}


def eager_obs(rng, step):
    obs = {k: rng.standard_normal(n) for k, n in SIZES.items()}
    obs["step"] = step
    obs["instruction"] = "open the drawer"
    return obs


def bench_direct(steps):
    ns: dict = {}
    exec(compile(POLICY, "policy.py", "exec"), ns)
    pol = ns["Policy"]({})
    rng = np.random.default_rng(0)
    pol.reset(Observation(eager_obs(rng, 0)))
    samples = [eager_obs(rng, i) for i in range(steps)]
    t0 = time.perf_counter()
    for e in samples:
        obs = Observation({k: (v.view() if isinstance(v, np.ndarray) else v)
                           for k, v in e.items()})
        pol.act(obs)
    return (time.perf_counter() - t0) / steps


def bench_backend(backend, steps, starts, root: Path):
    pdir = root / "policy"
    pdir.mkdir(exist_ok=True)
    (pdir / "policy.py").write_text(POLICY)
    cfg = SandboxConfig(backend=backend)
    start_s, close_s = [], []
    for i in range(starts):
        t0 = time.perf_counter()
        pp = PolicyProcess(pdir, {"action_dim": 12}, root / f"scratch_{backend}_{i}", cfg)
        pp.start()
        t1 = time.perf_counter()
        pp.close()
        start_s.append(t1 - t0)
        close_s.append(time.perf_counter() - t1)
    rng = np.random.default_rng(0)
    samples = [eager_obs(rng, i) for i in range(steps)]
    img = rng.integers(0, 255, (256, 256, 3), dtype=np.uint8)
    lazy = ["robot0_agentview_left_image", "robot0_agentview_right_image",
            "robot0_eye_in_hand_image", "robot0_agentview_left_depth"]
    fetch = lambda name: img
    with PolicyProcess(pdir, {"action_dim": 12}, root / f"scratch_{backend}", cfg) as pp:
        pp.reset(samples[0], lazy, {}, fetch)
        for e in samples[:100]:  # warm-up
            pp.act(e, lazy, {}, fetch)
        per = []
        t0 = time.perf_counter()
        for e in samples:
            t = time.perf_counter()
            pp.act(e, lazy, {}, fetch)
            per.append(time.perf_counter() - t)
        mean = (time.perf_counter() - t0) / steps
        n_img = max(200, steps // 10)
        t0 = time.perf_counter()
        for e in samples[:n_img]:
            pp.act({**e, "read_image": True}, lazy, {}, fetch)
        img_step = (time.perf_counter() - t0) / n_img
    per.sort()
    return {"start_mean": statistics.mean(start_s), "start_min": min(start_s),
            "start_max": max(start_s), "close_mean": statistics.mean(close_s),
            "act_mean": mean, "act_p50": per[len(per) // 2],
            "act_p99": per[int(len(per) * 0.99)], "act_img": img_step}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--starts", type=int, default=10)
    ap.add_argument("--backends", nargs="*", default=None)
    args = ap.parse_args(argv)
    backends = args.backends or available_backends()
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}; backends here: "
          f"{', '.join(available_backends())}; {args.steps} steps, {args.starts} start-ups")
    direct = bench_direct(args.steps)
    print(f"\ndirect in-process act() (same Observation class): {direct * 1e6:8.1f} us/step")
    print(f"\n{'backend':8s} {'act mean':>10s} {'p50':>8s} {'p99':>8s} {'overhead':>10s} "
          f"{'+1 lazy img':>12s} {'start-up mean [min-max]':>26s} {'close':>8s}")
    with tempfile.TemporaryDirectory(prefix="clo-bench-") as tmp:
        for be in backends:
            r = bench_backend(be, args.steps, args.starts, Path(tmp))
            print(f"{be:8s} {r['act_mean'] * 1e6:8.1f}us {r['act_p50'] * 1e6:6.1f}us "
                  f"{r['act_p99'] * 1e6:6.1f}us {(r['act_mean'] - direct) * 1e6:8.1f}us "
                  f"{r['act_img'] * 1e6:10.1f}us "
                  f"{r['start_mean'] * 1e3:9.1f} ms [{r['start_min'] * 1e3:.0f}-"
                  f"{r['start_max'] * 1e3:.0f}]   {r['close_mean'] * 1e3:6.1f} ms")
    print("\n'overhead' = sandboxed act() minus the direct call; '+1 lazy img' = a step that "
          "also reads one lazy 256x256x3 uint8 image (fetch + transfer).")


if __name__ == "__main__":
    main()
