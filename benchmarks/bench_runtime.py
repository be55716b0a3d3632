"""Runtime benchmark on real OpenDrawer cases: sandbox overhead, camera reads, worker scaling.

    /work/venv/bin/python benchmarks/bench_runtime.py [--steps 200] [--cases 4] [--horizon 40]
        [--sizes 128 256] [--workers 2] [--quick]

Prints, in one run on the same cases:

(a) steps/s of a state-only policy through the sandbox (ObservationBuilder.eager() + sandboxed
    act() + env step, i.e. the episode runner's loop) vs the same policy called in-process on
    the bare robosuite env (robosuite's own observation dict, observables on). Target >= 0.9.
(b) the cost of one camera read through the runtime (a step whose policy reads one RGB image
    minus a step whose policy reads nothing, same process, same state) vs a bare
    ``mujoco.Renderer`` pass of the same size and render flags. Target <= 1.2x. Also the
    transport alone (a constant array from ``fetch``) through shared memory vs the pipe.
(c) episodes/s of ``Evaluator.run`` with 1 and N workers on the same cases (warm: after one
    run that started the pool and built the simulators; cold numbers shown too). Target
    >= 1.8x for 2 workers on 2 idle cores.

Numbers only, no assertions. On a shared machine, timings are noisy: each figure is the
median of repeated, interleaved rounds.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from types import SimpleNamespace

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from clo.obs.builder import ObservationBuilder  # noqa: E402
from clo.obs.schema import interface_dict  # noqa: E402
from clo.runtime.backends import resolve_backend  # noqa: E402
from clo.runtime.policy_process import PolicyProcess  # noqa: E402
from clo.runtime.sandbox import SandboxConfig  # noqa: E402
from clo.runtime.evaluator import Evaluator  # noqa: E402
from clo.sim.cases import make_cases  # noqa: E402
from clo.sim.registry import make_env  # noqa: E402

TASK = "OpenDrawer"

POLICY = textwrap.dedent("""
    import numpy as np

    class Policy:
        def __init__(self, interface):
            self.gain = 4.0
        def reset(self, obs):
            self.t = 0
        def act(self, obs):
            self.t += 1
            a = np.zeros(12)
            a[6], a[11] = -1.0, -1.0
            eef = np.asarray(obs["robot0_eef_pos"])
            q = np.asarray(obs["robot0_joint_pos"])
            g = np.asarray(obs["robot0_gripper_qpos"])
            a[2] = np.clip(0.3 * np.sin(self.t / 8.0) + 0.05 * (1.0 - eef[2]) + 0.01 * q[0], -1, 1)
            a[6] = 1.0 if g[0] > 0.039 and self.t > 30 else -1.0
            if obs.get("bench_read"):
                a[0] = obs[obs["bench_read"]].mean() / 2550.0
            return a
""")


def median(xs):
    return statistics.median(xs)


def fresh_env(case):
    env = make_env(TASK, case)
    env.reset_to_case(case)
    return env


def in_process_policy():
    ns: dict = {}
    exec(compile(POLICY, "policy.py", "exec"), ns)
    return ns["Policy"]


# ---------------------------------------------------------------------------------------------
# (a) state-only steps/s


def state_only_steps(env_bare, env_sand, case, steps: int, pdir: Path, scratch: Path,
                     option: str, cfg: SandboxConfig) -> dict:
    """Per-step wall times of the same policy, bare vs sandboxed, stepped in lockstep on two
    simulators of the same case (so that load changes hit both alike).

    bare: the policy called in-process on the bare robosuite env (robosuite's own observation
    dict, its observables on). sandboxed: the episode runner's loop, builder.eager() + sandboxed
    act() + env step."""
    env_bare.reset_to_case(case)
    env_sand.reset_to_case(case)
    assert env_bare._observables["robot0_eef_pos"].is_enabled()
    pol = in_process_policy()({})
    obs = env_bare._get_observations(force_update=True)
    pol.reset(obs)
    b = ObservationBuilder(env_sand, option)
    iface = interface_dict(option, TASK, env_sand.instruction(), steps, 128, 128)
    bare_t, sand_t = [], []
    t_start = time.perf_counter()
    with PolicyProcess(pdir, iface, scratch, cfg) as pp:
        startup = time.perf_counter() - t_start
        b.begin_step()
        eager = b.eager()
        pp.reset(eager, b.lazy, b.absent, b.fetch)
        for _ in range(steps):
            t = time.perf_counter()
            a = pol.act(obs)
            obs, _, _, _ = env_bare.step(np.clip(a, -1, 1))  # = KitchenEnv.step_action, + obs
            env_bare.update_latches()
            env_bare.step_count += 1
            env_bare.check_success()
            t1 = time.perf_counter()
            a = pp.act(eager, b.lazy, b.absent, b.fetch)
            b.record_action(a)
            env_sand.step_action(a)
            b.begin_step()
            eager = b.eager()
            t2 = time.perf_counter()
            bare_t.append(t1 - t)
            sand_t.append(t2 - t1)
    b.close()
    assert sum(b.render_passes.values()) == 0
    return {"bare_med": median(bare_t), "sand_med": median(sand_t),
            "bare_mean": statistics.mean(bare_t), "sand_mean": statistics.mean(sand_t),
            "startup": startup}


# ---------------------------------------------------------------------------------------------
# (b) camera read vs bare renderer


def bare_renderer(env, size: int, default_flags: bool = False):
    """A bare ``mujoco.Renderer`` pass of the left camera: returns ``(render_once, close)``."""
    m, d = env.sim.model._model, env.sim.data._data
    r = mujoco.Renderer(m, size, size)
    opt = mujoco.MjvOption()
    if not default_flags:  # what the builder uses: shadows/reflections off, visual geoms only
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        opt.geomgroup[0] = 0

    def once():
        r.update_scene(d, camera="robot0_agentview_left", scene_option=opt)
        return r.render()
    return once, r.close


def camera_read(env, size: int, reps: int, pdir: Path, scratch: Path, cfg: SandboxConfig,
                fake: np.ndarray | None = None) -> dict:
    """Medians of: a bare Renderer pass, act() without a read, act() reading
    robot0_agentview_left_image, measured interleaved (load changes hit all three alike).

    ``fake``: fetch returns this array instead of rendering (transport only; no bare pass)."""
    b = ObservationBuilder(env, "full", height=size, width=size)
    fetch = (lambda name: fake) if fake is not None else b.fetch
    iface = interface_dict("full", TASK, env.instruction(), 10, size, size)
    bare_once, bare_close = bare_renderer(env, size) if fake is None else (None, lambda: None)
    bare, no, yes = [], [], []
    with PolicyProcess(pdir, iface, scratch, cfg) as pp:
        b.begin_step()
        eager = b.eager()
        pp.reset(eager, b.lazy, b.absent, fetch)
        read = dict(eager, bench_read="robot0_agentview_left_image")
        for _ in range(3):
            b.begin_step()
            pp.act(read, b.lazy, b.absent, fetch)
            if bare_once:
                bare_once()
        for _ in range(reps):
            if bare_once:
                t = time.perf_counter()
                bare_once()
                bare.append(time.perf_counter() - t)
            b.begin_step()
            t = time.perf_counter()
            pp.act(eager, b.lazy, b.absent, fetch)
            no.append(time.perf_counter() - t)
            b.begin_step()
            t = time.perf_counter()
            pp.act(read, b.lazy, b.absent, fetch)
            yes.append(time.perf_counter() - t)
    b.close()
    bare_close()
    out = {"no": median(no), "yes": median(yes), "read": median(yes) - median(no)}
    if bare:
        out["bare"] = median(bare)
    return out


def bare_default_s(env, size: int, reps: int) -> float:
    once, close = bare_renderer(env, size, default_flags=True)
    once()
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        once()
        ts.append(time.perf_counter() - t)
    close()
    return median(ts)


def parallel_capacity(n: int) -> float:
    """Speed-up of n processes doing pure-Python busy work vs one doing it n times (what this
    machine gives right now, whatever runs beside us)."""
    import multiprocessing
    work = 2_000_000
    t0 = time.perf_counter()
    for _ in range(n):
        _busy(work)
    serial = time.perf_counter() - t0
    with multiprocessing.get_context("spawn").Pool(n) as pool:
        pool.map(_busy, [10] * n)
        t0 = time.perf_counter()
        pool.map(_busy, [work] * n)
        par = time.perf_counter() - t0
    return serial / par


def _busy(n: int) -> int:
    s = 0
    for i in range(n):
        s += i
    return s


# ---------------------------------------------------------------------------------------------
# (c) workers


def evaluator_eps(cases, horizon: int, workers: int, pdir: Path, root: Path) -> tuple[float, float]:
    """(cold episodes/s incl. pool start and simulator builds, warm episodes/s)."""
    runtime = SimpleNamespace(workers=workers, sandbox="auto", memory_mb=4096, step_timeout_s=20.0,
                              init_timeout_s=30.0, episode_timeout_s=600.0, progress=False)
    obs = SimpleNamespace(option="full", height=128, width=128, shadows=False, reflections=False)
    iface = interface_dict("full", TASK, "", horizon, 128, 128)
    with Evaluator(TASK, horizon, obs, runtime, root / f"w{workers}") as ev:
        t0 = time.perf_counter()
        first = ev.run(pdir, iface, cases, f"{workers} workers (cold)")
        cold = len(cases) / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        second = ev.run(pdir, iface, cases, f"{workers} workers (warm)")
        warm = len(cases) / (time.perf_counter() - t0)
    for a, b in zip(first, second):
        assert (a.steps, a.success) == (b.steps, b.success) and not a.error, a.error
        assert np.array_equal(a.trace["actions"], b.trace["actions"])
    return cold, warm


def load_note() -> str:
    try:
        l1, l5, _ = os.getloadavg()
        return f"load average {l1:.1f} (1 min) / {l5:.1f} (5 min) on {os.cpu_count()} CPUs"
    except OSError:
        return f"{os.cpu_count()} CPUs"


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=200, help="steps per state-only round (a)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds for (a)")
    ap.add_argument("--reps", type=int, default=30, help="camera reads per measurement (b)")
    ap.add_argument("--sizes", type=int, nargs="*", default=[128, 256])
    ap.add_argument("--cases", type=int, default=4, help="episodes per evaluator run (c)")
    ap.add_argument("--horizon", type=int, default=40, help="steps per episode (c)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="small numbers everywhere (smoke test)")
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.rounds, args.reps, args.cases, args.horizon = 40, 1, 5, 2, 10
    return args


def section_a(args, env, cases, pdir: Path, root: Path, cfg: SandboxConfig, summary: list) -> None:
    """(a) state-only steps/s, sandboxed vs in-process, for obs=full and obs=no_geom."""
    env2 = fresh_env(cases[0])
    print(f"(a) state-only policy, {args.steps} steps x {args.rounds} rounds, case "
          f"{cases[0].case_id}, bare and sandboxed stepped in lockstep")
    for option in ("full", "no_geom"):
        rs = [state_only_steps(env2, env, cases[0], args.steps, pdir, root / f"sa{option}{i}",
                               option, cfg) for i in range(args.rounds)]
        bm, sm = median([r["bare_med"] for r in rs]), median([r["sand_med"] for r in rs])
        ba, sa = median([r["bare_mean"] for r in rs]), median([r["sand_mean"] for r in rs])
        print(f"    obs={option:8s} in-process bare env {1 / bm:6.1f} steps/s ({1e3 * bm:.2f} "
              f"ms/step), sandboxed {1 / sm:6.1f} steps/s ({1e3 * sm:.2f} ms/step): ratio "
              f"{bm / sm:.3f} (medians; means give {ba / sa:.3f})")
        if option == "full":
            summary.append(("(a) sandbox / in-process steps/s (obs=full)", f"{bm / sm:.3f}",
                            ">= 0.9"))
    print(f"    (policy process start-up {1e3 * median([r['startup'] for r in rs]):.0f} ms per "
          "episode, not in the rates; the sandboxed loop skips robosuite's observables, "
          "which the bare env computes)")
    del env2


def section_b(args, env, pdir: Path, root: Path, cfg: SandboxConfig, summary: list) -> None:
    """(b) one camera read through the runtime vs a bare render, then the transport alone."""
    print(f"\n(b) one camera read (robot0_agentview_left_image), median of {args.reps}")
    for size in args.sizes:
        r = camera_read(env, size, args.reps, pdir, root / f"rb{size}", cfg)
        bare_def = bare_default_s(env, size, max(3, args.reps // 3))
        ratio_b = r["read"] / r["bare"]
        print(f"    {size}x{size}: bare Renderer pass {1e3 * r['bare']:6.2f} ms; through the "
              f"runtime {1e3 * r['read']:6.2f} ms (act {1e3 * r['no']:.2f} -> "
              f"{1e3 * r['yes']:.2f} ms)  ratio {ratio_b:.3f}   [bare with default flags, "
              f"shadows+reflections on: {1e3 * bare_def:6.2f} ms]")
        summary.append((f"(b) camera read / bare render, {size}x{size}", f"{ratio_b:.3f}",
                        "<= 1.2"))
    print("    transport only (fetch returns a constant array; shared memory vs pipe):")
    for size in args.sizes:
        img = np.random.default_rng(0).integers(0, 255, (size, size, 3), dtype=np.uint8)
        pts = np.random.default_rng(0).random((size, size, 3), dtype=np.float32)
        for what, arr in (("uint8 RGB", img), ("float32 points", pts)):
            res = {}
            for label, shm_mb in (("pipe", 0), ("shm", 64)):
                c = SandboxConfig(step_timeout_s=20.0, shm_mb=shm_mb)
                res[label] = camera_read(env, size, max(args.reps, 100), pdir,
                                         root / f"t{size}{shm_mb}", c, fake=arr)["read"]
            print(f"      {size}x{size} {what:15s} ({arr.nbytes / 1024:6.0f} KiB): pipe "
                  f"{1e6 * res['pipe']:7.1f} us, shared memory {1e6 * res['shm']:7.1f} us "
                  f"per read")


def section_c(args, cases, pdir: Path, root: Path, summary: list) -> None:
    """(c) Evaluator.run episodes/s with 1 and N workers, warm and cold."""
    print(f"\n(c) Evaluator.run, {len(cases)} episodes of {args.horizon} steps "
          f"(state-only policy, obs=full)")
    cold1, warm1 = evaluator_eps(cases, args.horizon, 1, pdir, root)
    coldn, warmn = evaluator_eps(cases, args.horizon, args.workers, pdir, root)
    print(f"    1 worker  : {warm1:.3f} episodes/s warm ({cold1:.3f} cold, incl. simulator "
          "build)")
    print(f"    {args.workers} workers : {warmn:.3f} episodes/s warm ({coldn:.3f} cold, incl. "
          "pool start + simulator builds)")
    cap = parallel_capacity(args.workers)
    print(f"    speed-up {warmn / warm1:.2f}x warm, {coldn / cold1:.2f}x cold; this machine "
          f"now gives {cap:.2f}x for {args.workers} processes of pure busy work")
    summary.append((f"(c) episodes/s {args.workers} workers / 1 worker (warm)",
                    f"{warmn / warm1:.2f}x", f">= 1.8x on idle cores (machine now: {cap:.2f}x)"))


def main(argv=None):
    args = parse_args(argv)
    cases = make_cases(TASK, "test", max(args.cases, 1))
    backend = resolve_backend("auto")
    print(f"clo runtime benchmark: task {TASK}, sandbox backend {backend}, python "
          f"{sys.version.split()[0]}, mujoco {mujoco.__version__}, MUJOCO_GL="
          f"{os.environ.get('MUJOCO_GL')}; {load_note()}")
    print("NOTE: the machine may be shared; figures are medians of interleaved rounds, "
          "but still noisy.\n")
    summary: list = []
    with tempfile.TemporaryDirectory(prefix="clo-bench-") as tmp:
        root = Path(tmp)
        pdir = root / "policy"
        pdir.mkdir()
        (pdir / "policy.py").write_text(POLICY)
        cfg = SandboxConfig(step_timeout_s=20.0)
        env = fresh_env(cases[0])
        section_a(args, env, cases, pdir, root, cfg, summary)
        section_b(args, env, pdir, root, cfg, summary)
        del env
        section_c(args, cases, pdir, root, summary)

    print(f"\nsummary ({load_note()}):")
    for name, value, target in summary:
        print(f"    {name:45s} {value:>8s}   target {target}")


if __name__ == "__main__":
    main()
