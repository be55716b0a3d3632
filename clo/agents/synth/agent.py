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
import shutil
from pathlib import Path

import numpy as np

from clo.agents.base import AgentTurn
from clo.agents.synth import analysis
from clo.agents.synth.demos import load_demos
from clo.method.workspace import Workspace

TEMPLATES = Path(__file__).parent / "templates"
POS_SCALE = 0.05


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
        if ws.archive.exists():
            refs = sorted(p.name for p in ws.archive.iterdir() if p.is_dir())
            log({"step": "inspect_archive", "implementations": refs,
                 "decision": "not reused: the waypoint synthesizer derives this task's phases from its demos"})
        self.write(ws, params, changelog=[f"generation 1: synthesized from {len(demos)} demonstrations"])
        return turn

    def synthesize(self, demos, iface: dict, log) -> dict:
        waypoints, reasons, durations, speeds, grips = [], [], [], [], []
        for d in demos:
            kf = analysis.rdp(d.eef, tol=0.01)
            k, why = analysis.interaction_index(d, kf)
            pre = d.eef[kf[k - 1]] if k > 1 else d.eef[kf[k]] + np.array([0, 0, 0.10])
            t_pre = kf[k - 1] if k > 1 else 0
            wps = np.array([pre, d.eef[kf[k]], d.eef[-1]])
            waypoints.append(wps)
            reasons.append(why)
            durations.append([t_pre, kf[k] - t_pre, len(d.eef) - kf[k]])
            speeds.append([analysis.segment_speed(d, 0, t_pre), analysis.segment_speed(d, t_pre, kf[k]),
                           analysis.segment_speed(d, kf[k], len(d.eef) - 1)])
            grips.append([np.median(d.gripper_cmd[:max(t_pre, 1)]), np.median(d.gripper_cmd[t_pre:kf[k] + 1]),
                          np.median(d.gripper_cmd[kf[k]:])])
        log({"step": "keyframes", "interaction": reasons,
             "waypoints_world": [np.round(w, 3).tolist() for w in waypoints]})
        z_prior = float(np.mean([w[1][2] for w in waypoints]))
        groups = set(iface["groups"])
        if "gt_geom" in groups:
            candidates = analysis.label_candidates(demos)
        else:
            candidates = analysis.colour_candidates(demos, k=10, seed=self.seed)
        scored = []
        for spec in candidates:
            score, located = analysis.score_target(spec, demos, waypoints, z_prior)
            scored.append((score, spec, located))
        scored.sort(key=lambda s: s[0])
        log({"step": "choose_target", "candidates": len(candidates),
             "best": [{"spec": s, "spread_m": round(v, 4)} for v, s, _ in scored[:5]]})
        score, target, located = scored[0]
        if not np.isfinite(score):
            # Nothing perceivable explains the motion: move relative to the robot base instead.
            target = {"mode": "none"}
            located = [d.base_pos + np.array([0.0, 0.0, 0.0]) for d in demos]
        offsets = np.mean([w - p for w, p in zip(waypoints, located)], axis=0)
        from_base = np.mean([p - d.base_pos for p, d in zip(located, demos)], axis=0)
        dur = np.mean(durations, axis=0)
        spd = np.mean(speeds, axis=0) / POS_SCALE
        grip = np.sign(np.mean(grips, axis=0))
        grip[grip == 0] = -1.0
        part = target.get("part", "target").split("_")[0]
        names = [f"approach_{part}", f"engage_{part}", f"move_{part}"]
        phases = []
        for i, name in enumerate(names):
            phases.append({
                "name": name, "offset": [round(float(x), 4) for x in offsets[i]],
                "gripper": float(grip[i]), "tol": [0.02, 0.012, 0.01][i],
                "gain": [1.5, 1.2, 1.0][i],
                "max_speed": round(float(np.clip(spd[i] * 1.3, 0.3, 1.0)), 3),
                "max_steps": int(2 * dur[i] + 40), "extend": 0.0,
            })
        return {"task": iface["task"], "target": target, "target_z_prior": round(z_prior, 4),
                "target_from_base": [round(float(x), 4) for x in from_base],
                "stall_window": 15, "stall_tol": 0.002, "phases": phases,
                "demo_spread_m": round(float(score), 4) if np.isfinite(score) else None}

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
        changes = self.revise(params, [d for d in diagnoses if d != "success"])
        turn.transcript.append({"step": "revise", "changes": changes})
        changelog.append(f"generation {task['generation']} (from {task['revise_from']}): "
                         + ("; ".join(changes) if changes else "no failure to address; unchanged"))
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
        last = phases[-1].split(" ")[0] if phases else ""
        final = params["phases"][-1]["name"]
        if last != final:
            return f"stuck:{last}"
        moving = np.linalg.norm(eef[-1] - eef[-min(20, len(eef))]) > 0.01
        return "final_still_moving" if moving else "final_reached_not_done"

    @staticmethod
    def revise(params: dict, diagnoses: list[str]) -> list[str]:
        changes = []
        phases = {p["name"]: p for p in params["phases"]}
        final = params["phases"][-1]
        counts = {d: diagnoses.count(d) for d in sorted(set(diagnoses))}
        for diag, n in sorted(counts.items(), key=lambda kv: -kv[1]):
            if diag == "final_reached_not_done":
                final["extend"] = round(final["extend"] + 0.04, 4)
                changes.append(f"{n} episode(s) finished the last phase without success: move "
                               f"{final['extend']:.2f} m further along it")
            elif diag == "final_still_moving":
                final["max_speed"] = round(min(1.0, final["max_speed"] * 1.3), 3)
                final["gain"] = round(final["gain"] * 1.2, 3)
                changes.append(f"{n} episode(s) ran out of time in the last phase: faster ({final['max_speed']})")
            elif diag.startswith("stuck:") and diag[6:] in phases:
                p = phases[diag[6:]]
                p["tol"] = round(p["tol"] * 1.5, 4)
                p["max_steps"] = int(p["max_steps"] * 0.7) + 5
                changes.append(f"{n} episode(s) stuck in {p['name']}: looser tolerance {p['tol']} m, "
                               f"advance after {p['max_steps']} steps")
            elif diag == "target_not_seen":
                t = params["target"]
                if t.get("mode") == "colour":
                    t["tol"] = round(t["tol"] * 1.3, 2)
                    changes.append(f"{n} episode(s) did not see the target: colour tolerance {t['tol']}")
                elif t.get("mode") == "label" and "_" in t["part"]:
                    t["part"] = t["part"].split("_")[0]
                    changes.append(f"{n} episode(s) did not see the target: match any '{t['part']}' part")
            elif diag == "error":
                changes.append(f"{n} episode(s) raised; code re-rendered from the parameter block")
        return changes

    # ------------------------------------------------------------ output
    @staticmethod
    def write(ws: Workspace, params: dict, changelog: list[str]) -> None:
        out = ws.policy_dir
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
        t = params["target"]
        target_text = (f"GT-Geom label class={t['class']!r} part~{t['part']!r}" if t["mode"] == "label"
                       else f"colour {t.get('rgb')} +- {t.get('tol')}" if t["mode"] == "colour"
                       else "none (offsets from the robot base)")
        doc = "\n".join([
            f"Policy for {params['task']}, written by clo's offline synthesizer (model=synth).", "",
            f"Target: {target_text}, located once from the agent-view cameras.",
            "Phases: " + " -> ".join(p["name"] for p in params["phases"]) + "; each moves the end effector",
            "to a waypoint offset from the target (offsets averaged over the demos) and advances when",
            "the waypoint is reached, progress stalls, or its step budget runs out.", "",
            "Changelog:", *[f"- {c}" for c in changelog],
        ])
        template = (TEMPLATES / "waypoint_policy.py").read_text()
        code = template.replace("__DOCSTRING__", doc).replace("__PARAMS__", pprint.pformat(params, width=100, sort_dicts=False))
        (out / "policy.py").write_text(code)
        shutil.copy(TEMPLATES / "perception.py", out / "perception.py")
        (out / "params.json").write_text(json.dumps(params, indent=1))
        (out / "changelog.json").write_text(json.dumps(changelog, indent=1))
