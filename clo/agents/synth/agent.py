"""The embedded offline coding agent: writes waypoint-phase policies from demos, revises them.

Generation 1 (``initial``): find keyframes in each demo, the interaction point, and the scene
element (GT-Geom label, or colour when labels are removed) whose position best explains the
demonstrated waypoints; write a policy that perceives that element and moves relative to it.
Later generations (``improve``): diagnose failed Train episodes from their traces and revise the
parameter block. The generated package is plain Python: ``policy.py`` + ``perception.py``.
"""
from __future__ import annotations

import json
import pprint
import re
import shutil
from pathlib import Path

import numpy as np

from clo.agents.synth import analysis, transfer
from clo.agents.synth.demos import load_demos
from clo.agents.synth.revise import drive_block, next_steps, revise
from clo.agents.synth.templates import perception
from clo.protocols import AgentTurn, Workspace

TEMPLATES = Path(__file__).parent / "templates"
GO_BASE = re.compile(r"\[go ([0-9.]+) base ([0-9.]+)\]")  # the generated policy's phase label
POS_SCALE = 0.05
MIN_CLUSTER = 2  # demos a phase program is written from
TURN_BEYOND = 1.25  # the last phase turns this much of the demonstrated turn
RELIABLE_SPREAD = 0.1  # m: a target whose demo waypoints vary more than this explains nothing
RETRIES = 2      # times a policy starts over when its last phase is done and the task is not


class SynthAgent:
    name = "synth"

    def __init__(self, seed: int = 0):
        self.seed = seed

    # ------------------------------------------------------------ generation 1
    def initial(self, ws: Workspace) -> AgentTurn:
        turn = AgentTurn()
        log = turn.transcript.append
        iface = ws.interface()
        demos = load_demos(ws.demos, iface["cameras"])
        log({"step": "read_demos", "demos": len(demos), "steps": [len(d.eef) for d in demos]})
        params = self.synthesize(demos, iface, log)
        changelog = [f"generation 1: synthesized from {len(demos)} demonstrations"]
        if ws.archive.exists():
            turn.references_used = transfer.reuse(params, ws.archive, log)
            for name in turn.references_used:
                changelog.append(f"reused from archived {name}: " + "; ".join(params["reused"][name]))
        self.write(ws, params, changelog)
        return turn

    def synthesize(self, demos, iface: dict, log) -> dict:
        """One phase program per demo cluster. The main program is the largest cluster's whose
        targets explain its demos (spread under ``RELIABLE_SPREAD``); the others are alternatives
        the policy switches to when their targets are the ones in view."""
        clusters = analysis.demo_clusters(demos)
        kept = [(c, self.program(*c, iface, log)) for i, c in enumerate(clusters) if i == 0 or len(c[0]) >= MIN_CLUSTER]
        kept.sort(key=lambda cp: not reliable(cp[1]))  # stable: by size within each kind
        for k, (_, prog) in enumerate(kept):  # a program whose targets only its own demos show is chosen first
            others = [d for j, (c, _) in enumerate(kept) if j != k for d in c[0]]
            prog["exclusive"] = bool(others) and not any(self.targets_seen(prog["targets"], d) for d in others)
        main, alternatives = kept[0][1], [prog for _, prog in kept[1:]]
        if len(kept) > 1:
            log({"step": "programs", "main_from_demos": main["demos"],
                 "alternatives_from_demos": [a["demos"] for a in alternatives],
                 "why": f"the main program's targets explain its demos to within {RELIABLE_SPREAD} m, or none does"
                        if reliable(main) else "no program's targets explain its demos"})
        # What the demos show about the base (facts for later revisions; generation 1 keeps the
        # base still: base motion is not part of the demos' common phase structure)
        demo_base = analysis.base_motion(demos)
        log({"step": "base_motion", **demo_base})
        params = {"task": iface["task"], **main, "alternatives": alternatives, "stall_window": 15,
                  "stall_tol": 0.002, "rot_gain": 1.0, "retries": RETRIES, "demo_base": demo_base}
        if demo_base["demos_driving"] * 2 > len(demos):  # most demos drove the base: so does the policy
            params["drive"] = drive_block(demo_base)
            log({"step": "base_motion", "decision": f"{demo_base['demos_driving']} of {len(demos)} demos drove the "
                 f"base: drive until a waypoint is within {params['drive']['reach']:.2f} m of the arm base"})
        return params

    def program(self, demos, anchors, reasons, iface: dict, log) -> dict:
        log({"step": "anchors", "demos_used": len(demos), "how": reasons,
             "anchors": [f"{a.role}:{a.slot}" + (f":{a.event}" if a.event else "") for a in anchors[0]]})
        groups = set(iface["groups"])
        n_slots = max(a.slot for a in anchors[0]) + 1
        targets, offsets = [], {}
        for slot in range(n_slots):
            target, slot_offsets = self.locate_target(slot, demos, anchors, groups, log)
            targets.append(target)
            offsets.update(slot_offsets)
        by_contact = "contact" in groups and all("contact" in r for r in reasons)
        return {"targets": targets, "phases": waypoint_phases(demos, anchors, targets, offsets, by_contact),
                "demos": len(demos)}

    @staticmethod
    def targets_seen(targets: list[dict], demo) -> bool:
        obs = dict(demo.obs0, instruction=demo.instruction)
        return all(t["spec"]["mode"] == "none" or perception.locate(obs, t["spec"]) is not None for t in targets)

    def locate_target(self, slot: int, demos, anchors, groups: set, log) -> tuple[dict, dict]:
        """The scene element (or the robot base) that anchor slot ``slot`` moves relative to, and
        the demonstrated offset of each of the slot's anchors from it."""
        instructions = [d.instruction for d in demos]
        idx = [j for j, a in enumerate(anchors[0]) if a.slot == slot]
        ref = next(k for k, j in enumerate(idx) if anchors[0][j].role == "at")
        pos = [np.array([d.eef[anchors[i][j].t] for j in idx]) for i, d in enumerate(demos)]
        if "gt_geom" in groups:
            candidates = analysis.label_candidates(demos)
        else:
            anchor = [p[ref] for p in pos]
            candidates = (analysis.appearance_candidate(demos, anchor)
                          + analysis.colour_candidates(demos, anchor, k=4, seed=self.seed + slot))
        for radius in analysis.SEARCH_RADII:  # a wide place region (a sink basin): look further
            scored = analysis.rank_targets(
                [(*analysis.score_target(c, demos, pos, ref, radius=radius), c) for c in candidates], instructions)
            if scored and np.isfinite(scored[0][0]):
                break
        log({"step": "choose_target", "slot": slot, "candidates": len(candidates),
             "best": [{"spec": c, "spread_m": round(v, 4)} for v, _, c in scored[:5]]})
        # the robot base is the fallback target: it wins when no perceived one explains the
        # demonstrated waypoints better (a place region where demos released at varying spots)
        rots = analysis.base_rotations(demos)
        base_spread = analysis.spread_of(pos, [d.base_pos for d in demos], ref, rots)
        if scored and np.isfinite(scored[0][0]) and scored[0][0] <= base_spread:
            spread, located, spec = scored[0]
        else:
            spread, located, spec = float("nan"), [d.base_pos for d in demos], {"mode": "none"}
            log({"step": "choose_target", "slot": slot, "decision": "relative to the robot base",
                 "base_spread_m": round(base_spread, 4)})
        # every offset is written in the arm base's frame at step 0: the robot faces its fixture,
        # so the same numbers hold at any heading of the kitchen
        rel = [analysis.in_base(R, p - d.base_pos) for p, d, R in zip(located, demos, rots)]
        from_base = np.mean(rel, axis=0)
        err = max(np.linalg.norm(r - from_base) for r in rel)
        part = spec.get("part") or spec.get("class") or ("target" if spec["mode"] == "none" else spec["mode"])
        label_name = f"named{spec['named']}" if "named" in spec else f"{spec.get('class')}_{part}"
        target = {"name": label_name if spec["mode"] == "label" else part,
                  "spec": spec, "from_base": [round(float(x), 4) for x in from_base],
                  "search_radius": round(float(np.clip(err + 0.12, 0.15, 0.8)), 3),
                  "demo_spread_m": None if not np.isfinite(spread) else round(spread, 4)}
        mean = np.mean([analysis.in_base(R, p - loc) for p, loc, R in zip(pos, located, rots)], axis=0)
        return target, {j: mean[k] for k, j in enumerate(idx)}

    # ------------------------------------------------------------ later generations
    def improve(self, ws: Workspace) -> AgentTurn:
        turn = AgentTurn()
        params = json.loads((ws.policy_dir / "params.json").read_text())
        changelog = json.loads((ws.policy_dir / "changelog.json").read_text())
        task = ws.current()
        episodes = json.loads((ws.feedback(task["revise_from"]) / "train_episodes.json").read_text())
        traces = np.load(ws.feedback(task["revise_from"]) / "train_traces.npz", allow_pickle=False)
        diagnoses = [self.diagnose(ep, traces, params) for ep in episodes]
        turn.transcript.append({"step": "diagnose", "revise_from": task["revise_from"],
                                "episodes": [{"case_id": e["case_id"], "success": e["success"], "diagnosis": d}
                                             for e, d in zip(episodes, diagnoses)]})
        notes = ws.root / "notes" / "synth_attempts.json"
        attempts = json.loads(notes.read_text()) if notes.exists() else []
        successes = {row["generation"]: row["train_successes"] for row in ws.history()}
        steps = next_steps(attempts, task["revise_from"], successes)
        changes, fixes, taken = revise(params, diagnoses, steps)
        if not changes:  # nothing to address: the package stays byte-identical to its parent
            turn.transcript.append({"step": "revise", "search_steps": steps, "fixes": [],
                                    "changes": [], "decision": "no failure to address; package unchanged"})
            return turn
        params.setdefault("fixes", []).extend(fixes)  # what an archived copy lends to other tasks
        attempts += [{"parent": task["revise_from"], "generation": task["generation"], "fix": f, "step": taken[f]}
                     for f in fixes]
        notes.parent.mkdir(exist_ok=True)
        notes.write_text(json.dumps(attempts, indent=1))
        turn.transcript.append({"step": "revise", "search_steps": steps, "train_successes": successes,
                                "fixes": fixes, "steps_taken": taken, "changes": changes})
        changelog.append(f"generation {task['generation']} (from {task['revise_from']}): " + "; ".join(changes))
        self.write(ws, params, changelog)
        return turn

    def repair(self, ws: Workspace) -> AgentTurn:
        """Synthesized code does not raise by design; a crash means the package was edited: rewrite it."""
        params = json.loads((ws.policy_dir / "params.json").read_text())
        changelog = json.loads((ws.policy_dir / "changelog.json").read_text()) + ["repair: package rewritten"]
        self.write(ws, params, changelog)
        return AgentTurn(transcript=[{"step": "repair", "action": "re-rendered the package from params.json"}])

    @staticmethod
    def diagnose(ep: dict, traces, params: dict) -> str:
        if ep["success"]:
            return "success"
        if ep["error"]:
            return "error"
        key = f"case_{ep['case_id']}"
        phases = [str(p) for p in traces[f"{key}_phase"]]
        eef = traces[f"{key}_eef_pos"]
        if any("target_not_seen" in p for p in phases):
            return "target_not_seen"
        names = [p["name"] for p in params["phases"]]
        reached = [p.split(" ")[0] for p in phases]
        short = SynthAgent.short_of_reach(phases, params)
        if short:
            return "out_of_reach"
        grasps = [i for i, p in enumerate(params["phases"]) if p["hold"] and p["gripper"] > 0]
        if grasps and names[grasps[0]] in reached:
            after = [i for i, p in enumerate(reached) if p == names[grasps[0]]][-1] + 1
            releases = [i for i, p in enumerate(reached) if i >= after and any(
                p == q["name"] for q in params["phases"] if q["hold"] and q["gripper"] < 0)]
            held = traces[f"{key}_gripper_qpos"][after:releases[0] if releases else None]
            width = np.abs(held).sum(axis=1)  # while the object should be held
            if len(width) and np.median(width) < 0.004:
                return "missed_grasp"
        last = reached[-1] if reached else ""
        if last != names[-1]:
            return f"stuck:{last}"
        moving = np.linalg.norm(eef[-1] - eef[-min(20, len(eef))]) > 0.01
        return "final_still_moving" if moving else "final_reached_not_done"

    @staticmethod
    def short_of_reach(labels: list[str], params: dict, margin: float = 0.02) -> str:
        """The first moving phase that ended well short of its waypoint while that waypoint lay
        beyond the reach the demos showed (the labels carry "[go D base B]"), or ""."""
        reach = (params.get("demo_base") or {}).get("reach")
        if reach is None:
            return ""
        last: dict[str, tuple[float, float]] = {}
        for label in labels:
            m = GO_BASE.search(label)
            if m:
                last[label.split(" ")[0]] = (float(m.group(1)), float(m.group(2)))
        drive_reach = (params.get("drive") or {}).get("reach", reach)
        for p in params["phases"]:
            if p["hold"] or p["name"] not in last:
                continue
            go, base = last[p["name"]]
            if go > max(0.04, 3 * p["tol"]) and base > min(reach, drive_reach) - margin:
                return p["name"]
        return ""

    # ------------------------------------------------------------ output
    @staticmethod
    def write(ws: Workspace, params: dict, changelog: list[str]) -> None:
        out = ws.policy_dir
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
        def describe(t: dict) -> str:
            spec = t["spec"]
            if spec["mode"] == "label" and "named" in spec:
                return (f"{t['name']}: GT-Geom label of the object class the instruction names "
                        f"{'first' if spec['named'] == 0 else 'second'} (fixtures excluded)")
            if spec["mode"] == "label":
                return f"{t['name']}: GT-Geom label class={spec['class']!r} part~{spec['part']!r}"
            if spec["mode"] == "colour":
                return f"{t['name']}: colour {spec['rgb']} +- {spec['tol']}"
            if spec["mode"] == "appearance":
                return (f"{t['name']}: the colour the demos' cameras saw where they acted (mean RGB {spec['mean']}), "
                        "its densest patch near the prior")
            return f"{t['name']}: not perceived (offsets from the robot base)"
        doc = "\n".join([
            f"Policy for {params['task']}, written by clo's offline synthesizer (model=synth).", "",
            "Targets (located once from the agent-view cameras, near where the demos had them):",
            *[f"- {describe(t)}" for t in params["targets"]],
            "Phases: " + " -> ".join(p["name"] for p in params["phases"]) + ".",
            *[f"Alternative program {k + 1} (from {alt['demos']} demos whose structure differs; used when its "
              f"targets are in view): " + ", ".join(describe(t) for t in alt["targets"]) + "; phases "
              + " -> ".join(p["name"] for p in alt["phases"]) + "." for k, alt in enumerate(params.get("alternatives", []))],
            "Each moves the end effector to a waypoint offset from its target (offsets averaged over",
            "the demos) and advances when the waypoint is reached, progress stalls, or its step budget",
            "runs out; grasp/release phases wait for the gripper. When the last phase is done and the episode goes on"
            f" (the task is not done), the policy perceives the targets again and starts over (at most {params.get('retries', 0)} times)."
            + (f" Before a waypoint farther than {params['drive']['reach']:.2f} m from the arm base (horizontally),"
               " the base drives until it is within that reach." if params.get("drive") else ""), "",
            "Changelog:", *[f"- {c}" for c in changelog],
        ])
        template = (TEMPLATES / "waypoint_policy.py").read_text()
        code = template.replace("__DOCSTRING__", doc).replace("__PARAMS__", pprint.pformat(params, width=100, sort_dicts=False))
        (out / "policy.py").write_text(code)
        shutil.copy(TEMPLATES / "perception.py", out / "perception.py")
        (out / "params.json").write_text(json.dumps(params, indent=1))
        (out / "changelog.json").write_text(json.dumps(changelog, indent=1))


def reliable(program: dict) -> bool:
    """Whether every perceived target of a program explains its demos' waypoints (spread)."""
    spreads = [t["demo_spread_m"] for t in program["targets"] if t["spec"]["mode"] != "none"]
    return all(s is not None and s <= RELIABLE_SPREAD for s in spreads)


def waypoint_phases(demos, anchors, targets: list[dict], offsets: dict, by_contact: bool) -> list[dict]:
    """One phase per anchor (plus a grasp or release phase at each gripper event), timed and
    paced like the demos."""
    phases = []
    has_events = any(a.event for a in anchors[0])
    # Control orientation only when the demos turn the gripper (> 0.1 rad from its start).
    turns = max(np.degrees(2 * np.arccos(np.clip(np.abs(d.eef_quat @ d.eef_quat[0]), 0, 1))).max()
                for d in demos) > np.degrees(0.1)
    role_names = {"pre": "approach", "at": "reach", "via": "carry", "final": "retreat" if has_events else "move"}
    for j, a in enumerate(anchors[0]):
        prev = [anchors[i][j - 1].t if j else 0 for i in range(len(demos))]
        dur = np.mean([anchors[i][j].t - prev[i] for i in range(len(demos))])
        speed = np.mean([analysis.segment_speed(d, prev[i], anchors[i][j].t) for i, d in enumerate(demos)]) / POS_SCALE
        tname = targets[a.slot]["name"]
        phases.append({
            "name": f"{role_names[a.role]}_{tname}", "target": a.slot,
            "offset": [round(float(x), 4) for x in offsets[j]], "gripper": a.gripper,
            "tol": {"pre": 0.02, "at": 0.01 if a.event else (0.004 if by_contact else 0.012), "via": 0.03,
                    "final": 0.02 if has_events else 0.01}[a.role],
            "until_contact": bool(a.role == "at" and not a.event and by_contact),
            "gain": 1.5 if a.role in ("pre", "via") else 1.0,
            "max_speed": round(float(np.clip(speed * 1.3, 0.3, 1.0)), 3),
            "max_steps": int(2 * dur + 40), "hold": False,
            # push on through a touch-triggered interaction; and demos stop at the first step of
            # success, so their last waypoint sits on the threshold: go a little beyond it
            "extend": 0.03 if (a.role == "at" and not a.event and by_contact) else 0.02 if a.role == "final" else 0.0,
            "quat": [round(float(x), 4) for x in analysis.mean_quat(
                [analysis.quat_in_base(d.base_quat, d.eef_quat[anchors[i][j].t]) for i, d in enumerate(demos)])]
            if turns else None,
        })
        if a.event:
            phases.append({
                "name": f"{'grasp' if a.event == 'close' else 'release'}_{tname}", "target": a.slot,
                "offset": phases[-1]["offset"], "gripper": 1.0 if a.event == "close" else -1.0,
                "tol": 0.0, "gain": 1.0, "max_speed": 0.3,
                "max_steps": int(max(8, np.median([anchors[i][j].dwell for i in range(len(demos))]))),
                "extend": 0.0, "hold": True, "quat": phases[-1]["quat"],
            })
    if turns and len(phases) > 1:
        phases[-1]["quat"] = turned_further(phases[-2]["quat"], phases[-1]["quat"], TURN_BEYOND)
    return phases


def turned_further(q_from: list, q_to: list, factor: float) -> list:
    """``q_to`` turned on past ``q_from -> q_to`` by ``factor`` of that turn (at most 0.3 rad more):
    demos stop at the first step of success, so their last orientation sits on the threshold."""
    R0, R1 = perception.quat_to_mat(q_from), perception.quat_to_mat(q_to)
    rel = R0.T @ R1
    angle = float(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1.0, 1.0)))
    if angle < 0.1 or angle > np.pi - 0.05:
        return q_to
    axis = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]]) / (2 * np.sin(angle))
    more = min((factor - 1.0) * angle, 0.3)
    x, y, z = axis
    K = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    extra = np.eye(3) + np.sin(more) * K + (1 - np.cos(more)) * K @ K
    return [round(float(v), 4) for v in perception.mat_to_quat(R1 @ extra)]
