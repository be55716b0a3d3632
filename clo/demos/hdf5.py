"""Record expert demonstrations to HDF5 in RoboCasa's legacy (robomimic) layout, and replay them.

Layout: ``data`` (attr ``env_args``) / ``demo_N`` (attrs ``model_file``, ``ep_meta``,
``num_samples``, ``geom_table``) with datasets ``states`` (flattened MuJoCo state before each
action), ``actions``, ``rewards``, ``dones``, ``latches`` (JSON of latched task state per step), ``obs/<field>`` per step for non-camera fields and
``obs/<camera field>`` for step 0 only (shape (1, ...)), since rendering every step would cost
more than the demo itself and the agent needs only the initial view to locate targets.
``record_demos(..., camera_fields=(...))`` stores the named camera fields at every step instead
(shape (N, H, W, 3) uint8 for images, N = number of actions), as robomimic's ``SequenceDataset``
needs for image policies (``clo.bc``). ``data`` also carries ``total`` (the sum of
``num_samples``), like RoboCasa's files.
"""
from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from clo.demos.experts import make_expert
from clo.obs.builder import ObservationBuilder
from clo.obs.schema import FIELD_BY_NAME, present_fields
from clo.sim.cases import Case, make_case
from clo.sim.registry import get_task

SKIP_PER_STEP = {"instruction", "camera_names", "geom_table", "action_history"}


#: at most this many cases per demo are tried in all (the given cases and their replacements)
TRIES_PER_DEMO = 3
FAILED_ATTR = "failed_cases"  # data attribute: JSON list of the cases the expert failed, with reasons


@dataclass
class DemoRecord:
    case: Case
    success: bool
    steps: int
    #: the cases this slot tried first, in order, whose expert failed: ((case, reason), ...)
    failed: tuple = ()


def _obs_row(eager: dict) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in eager.items() if k not in SKIP_PER_STEP}


def check_camera_fields(camera_fields) -> tuple[str, ...]:
    """The names as a tuple; each must be a camera (lazy) field of the schema."""
    lazy = {f.name for f in present_fields("full") if f.lazy}
    unknown = [n for n in camera_fields if n not in lazy]
    if unknown:
        raise ValueError(f"not camera fields: {unknown}; choose from {sorted(lazy)}")
    return tuple(camera_fields)


def record_episode(env, case: Case, builder_kw: dict, camera_fields: tuple[str, ...] = ()) -> tuple[dict, bool]:
    """Run the expert on ``case``; the lazy fields in ``camera_fields`` are fetched at every step
    (``ep['frames']``), the other lazy fields at step 0 only (``ep['initial']``)."""
    env.reset_to_case(case)
    expert = make_expert(env)
    builder = ObservationBuilder(env, "full", **builder_kw)
    initial = {f.name: builder.fetch(f.name) for f in present_fields("full")
               if f.lazy and f.name not in camera_fields}
    frames = {name: [] for name in camera_fields}
    rows, states, actions, latches, success = [], [], [], [], False
    for _ in range(get_task(case.task).horizon):
        builder.begin_step()
        rows.append(_obs_row(builder.eager()))
        for name, seq in frames.items():
            seq.append(np.array(builder.fetch(name)))
        states.append(np.array(env.sim.get_state().flatten()))
        latches.append(json.dumps(env.latch_state()))
        a = np.clip(expert.act(), -1, 1)
        actions.append(a)
        builder.record_action(a)
        if env.step_action(a):
            success = True
            break
    ep = {
        "states": np.array(states), "actions": np.array(actions), "rows": rows, "initial": initial,
        "frames": {name: np.stack(seq) for name, seq in frames.items()}, "latches": latches,
        "model_file": env.model_xml(), "ep_meta": json.dumps(env.ep_meta, default=float),
        "geom_table": json.dumps(builder.table),
    }
    builder.close()
    return ep, success


def write_demo(group: h5py.Group, ep: dict) -> None:
    n = len(ep["actions"])
    group.attrs["model_file"] = ep["model_file"]
    group.attrs["ep_meta"] = ep["ep_meta"]
    group.attrs["geom_table"] = ep["geom_table"]
    group.attrs["num_samples"] = n
    group.create_dataset("states", data=ep["states"])
    group.create_dataset("actions", data=ep["actions"])
    # latched task state (not in the MuJoCo state), JSON per step, as recorded before each action
    group.create_dataset("latches", data=np.array(ep["latches"], dtype=h5py.string_dtype()))
    group.create_dataset("rewards", data=np.r_[np.zeros(n - 1), 1.0])
    group.create_dataset("dones", data=np.r_[np.zeros(n - 1), 1.0].astype(np.int64))
    obs = group.create_group("obs")
    for key in ep["rows"][0]:
        obs.create_dataset(key, data=np.stack([r[key] for r in ep["rows"]]))
    for key, value in ep["initial"].items():
        obs.create_dataset(key, data=value[None], compression="gzip", compression_opts=4)
    for key, value in ep.get("frames", {}).items():  # per step, one chunk per frame
        obs.create_dataset(key, data=value, chunks=(1, *value.shape[1:]), compression="gzip", compression_opts=4)


def demo_is_valid(group: h5py.Group, camera_fields: tuple[str, ...] = ()) -> bool:
    """Complete, and holds every field of ``camera_fields`` at every step."""
    try:
        n = group.attrs["num_samples"]
        return (len(group["actions"]) == len(group["states"]) == n > 0
                and all(len(group["obs"][name]) == n for name in camera_fields))
    except Exception:  # noqa: BLE001 - a truncated group is simply re-recorded
        return False


def record_demos(env, cases: list[Case], path: Path, builder_kw: dict | None = None,
                 progress=None, seed_base: int | None = None,
                 camera_fields: tuple[str, ...] = ()) -> list[DemoRecord]:
    """One successful expert demo per case, appended to ``path`` as ``demo_<slot>``; valid existing
    demos are kept (the run resumes).

    Without ``seed_base`` a case the expert fails is an error. With it (the run's
    ``split.seed_base``), Train cases are by definition the cases with a successful demo: a failed
    case gives its slot to the next unused case index of the same task, split and family
    (``max index + 1``, then on), so the same cases always give the same list, and the
    replacement stays in the split's own id range (disjoint from the other splits by
    construction, :mod:`clo.sim.cases`). ``DemoRecord.case`` is the case the slot ended with,
    ``DemoRecord.failed`` the ones it replaced; the failures are kept in the file
    (``data.attrs['failed_cases']``), so a resumed run neither simulates them again nor picks
    other cases. At most ``TRIES_PER_DEMO * len(cases)`` cases are tried; then a RuntimeError
    lists every failure.

    ``camera_fields`` (e.g. the three ``<camera>_image`` fields): stored at every step (see the
    module docstring); a kept demo without them at every step is recorded again."""
    camera_fields = check_camera_fields(camera_fields)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    spare = _spare_cases(cases, seed_base) if seed_base is not None else None
    with h5py.File(path, "a") as f:
        data = f.require_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": cases[0].task if cases else "", "type": 1,
                                             "env_kwargs": {"robots": "PandaOmron", "control_freq": 20}})
        slots = _DemoSlots(env, data, builder_kw or {}, camera_fields, spare, TRIES_PER_DEMO * len(cases))
        for i, first in enumerate(cases):
            slots.fill(f"demo_{i}", first)
            if progress:
                progress()
        data.attrs["total"] = sum(r.steps for r in slots.records)
    return slots.records


class _DemoSlots:
    """``record_demos``'s slots in an open file: a kept demo is kept, a case the expert failed
    (``data.attrs[FAILED_ATTR]``) is not simulated again, and a failed slot takes the next spare case."""

    def __init__(self, env, data: h5py.Group, builder_kw: dict, camera_fields: tuple[str, ...],
                 spare, max_tries: int):
        self.env, self.data, self.builder_kw, self.camera_fields = env, data, builder_kw, camera_fields
        self.spare, self.max_tries, self.tried = spare, max_tries, 0
        self.failures = {(c["case_id"], c["seed"]): c["reason"] for c in json.loads(data.attrs.get(FAILED_ATTR, "[]"))}
        self.records: list[DemoRecord] = []

    def fill(self, name: str, case: Case) -> None:
        failed = []
        while True:
            self.tried += 1
            reason = self._demo(name, case)
            if reason is None:
                self.records.append(DemoRecord(case, True, int(self.data[name].attrs["num_samples"]), tuple(failed)))
                return
            if self.spare is None:
                raise RuntimeError(f"the scripted expert failed on {case.task} case {case.case_id} "
                                   f"(split {case.split}); no demo can be recorded for it: {reason}")
            failed.append((case, reason))
            if self.tried >= self.max_tries:
                lost = [(c, r) for rec in self.records for c, r in rec.failed] + failed
                raise RuntimeError(
                    f"the scripted expert failed on {len(lost)} of the {self.tried} {case.task} {case.split} cases "
                    f"tried for {self.max_tries // TRIES_PER_DEMO} demos (at most {TRIES_PER_DEMO} per demo in all); "
                    + "; ".join(f"case {c.case_id}: {r}" for c, r in lost))
            case = next(self.spare)

    def _demo(self, name: str, case: Case) -> str | None:
        """None when slot ``name`` holds ``case``'s demo (kept, or recorded now), else why the expert failed."""
        group = self.data.get(name)
        if group is not None and demo_is_valid(group, self.camera_fields) and _demo_seed(group) == case.seed:
            return None
        key = (case.case_id, case.seed)
        if key in self.failures:
            return self.failures[key]
        reason = _record(self.env, case, self.builder_kw, self.data, name, self.camera_fields)
        if reason is not None:
            self.failures[key] = reason
            self.data.attrs[FAILED_ATTR] = json.dumps([{"task": case.task, "split": case.split, "case_id": k[0],
                                                        "seed": k[1], "reason": r} for k, r in self.failures.items()])
        self.data.file.flush()
        return reason


def replaced_cases(records: list[DemoRecord]) -> list[dict]:
    """run.json's ``replaced_cases``: one entry per failed case, naming the case tried next in its slot."""
    out = []
    for rec in records:
        chain = [c for c, _ in rec.failed] + [rec.case]
        for (case, reason), nxt in zip(rec.failed, chain[1:]):
            out.append({"split": case.split, "case_id": case.case_id, "replaced_by": nxt.case_id,
                        "reason": f"expert failed: {reason}"})
    return out


def _spare_cases(cases: list[Case], seed_base: int):
    """The unused case indices after the list's, in order, as cases of the same task, split, family."""
    if not cases:
        return iter(())
    task, split = cases[0].task, cases[0].split
    for c in cases:
        if (c.task, c.split) != (task, split) or make_case(task, split, c.index, seed_base) != c:
            raise ValueError(f"case {c} is not case {c.index} of {task} {split} with seed_base {seed_base}")
    start = max(c.index for c in cases) + 1
    return (make_case(task, split, index, seed_base) for index in itertools.count(start))


def _demo_seed(group: h5py.Group):
    return json.loads(group.attrs["ep_meta"])["case"]["seed"]


def _record(env, case: Case, builder_kw: dict, data: h5py.Group, name: str,
            camera_fields: tuple[str, ...] = ()) -> str | None:
    """Record the expert on ``case`` into ``data[name]``; None on success, else why it failed."""
    extra = {"camera_fields": camera_fields} if camera_fields else {}  # () keeps the 3-argument call
    try:
        ep, ok = record_episode(env, case, builder_kw, **extra)
    except Exception as err:  # noqa: BLE001 - a case the expert cannot run is a failed case
        return f"the expert raised {type(err).__name__}: {err}"
    if not ok:
        state = ", ".join(f"{k} {v:.3g}" for k, v in env.task_state().items() if isinstance(v, float))
        return f"no success in {len(ep['actions'])} steps" + (f" ({state})" if state else "")
    if name in data:
        del data[name]
    write_demo(data.create_group(name), ep)
    return None


#: what the agent's copy of a demo keeps: per-step datasets that are not simulator state, and the
#: meta every condition shares (the paper's agents get the instruction, not the scene's sampled
#: layout, object poses or case seed). ``states``, ``latches``, ``model_file`` and the full
#: ``ep_meta`` stay in the run directory's ``demos_full.hdf5``, which demo replay reads.
WORKSPACE_DATASETS = ("actions", "rewards", "dones")
WORKSPACE_META = ("task", "instruction")


def workspace_meta(ep_meta: str) -> str:
    """The non-privileged part of a demo's ``ep_meta`` JSON."""
    meta = json.loads(ep_meta)
    return json.dumps({k: meta[k] for k in WORKSPACE_META if k in meta})


def export_demos(src: Path, dst: Path, obs_option: str) -> None:
    """The agent's copy of the demos: the observation fields present under ``obs_option``, the
    actions, and the shared meta (:data:`WORKSPACE_META`); no simulator state."""
    present = {f.name for f in present_fields(obs_option)}
    with h5py.File(src, "r") as fi, h5py.File(dst, "w") as fo:
        fo.create_group("data")
        if "env_args" in fi["data"].attrs:
            fo["data"].attrs["env_args"] = fi["data"].attrs["env_args"]
        for name, g in fi["data"].items():
            og = fo["data"].create_group(name)
            og.attrs["num_samples"] = g.attrs["num_samples"]
            og.attrs["ep_meta"] = workspace_meta(g.attrs["ep_meta"])
            if "geom_table" in g.attrs and "geom_table" in present:
                og.attrs["geom_table"] = g.attrs["geom_table"]
            for key in [k for k in WORKSPACE_DATASETS if k in g]:
                fi.copy(g[key], og, name=key)
            oo = og.create_group("obs")
            for key, ds in g["obs"].items():
                if key in present and key in FIELD_BY_NAME:
                    fi.copy(ds, oo, name=key)


def replay_demo(env, group: h5py.Group) -> bool:
    """Rebuild the episode from its model XML and first state, step its actions, return success."""
    meta = json.loads(group.attrs["ep_meta"])
    case = Case(**meta["case"])
    latches = json.loads(group["latches"][0]) if "latches" in group else {}
    env.restore(group.attrs["model_file"], group["states"][0], case, latches, meta.get("controller_state"))
    return any(env.step_action(a) for a in group["actions"][()])  # episodes end at the first success
