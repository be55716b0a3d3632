"""The difficulty probe ``model=replay``: an engineered offline agent, not a coding model.

It writes, once, a package that replays open-loop the actions of the demonstration whose
initial robot state is nearest the episode's (``templates/replay_policy.py``; the actions and
start states travel beside it as ``replay.json``). It has no perception, so a task it solves
does not need closed-loop code. Later generations leave the package unchanged, so its row
measures open-loop replay, not tuning.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py

from clo.protocols import AgentTurn, Workspace
from clo.sim.spec import neutral_action

TEMPLATE = Path(__file__).parent / "templates" / "replay_policy.py"
DATA_FILE = "replay.json"
#: the observation groups compared at reset (what the robot knows of itself, no perception)
STATE_GROUPS = ("robot_state",)


def state_fields(interface: dict, demo_fields: set[str]) -> list[str]:
    """The fields the obs option gives in ``STATE_GROUPS`` that every demo recorded, sorted."""
    return sorted(name for name, f in interface["fields"].items()
                  if f["group"] in STATE_GROUPS and name in demo_fields)


def read_demos(path: Path, interface: dict) -> tuple[list[str], list[dict]]:
    """The state fields compared, and per demo (in demo order) its name, start state and actions."""
    with h5py.File(path, "r") as f:
        groups = sorted(f["data"].items(), key=lambda item: int(item[0].split("_")[1]))
        recorded = set.intersection(*(set(g["obs"]) for _, g in groups)) if groups else set()
        fields = state_fields(interface, recorded)
        demos = [{"name": name,
                  "start_state": [float(x) for field in fields for x in g["obs"][field][0].ravel()],
                  "actions": g["actions"][()].tolist()} for name, g in groups]
    return fields, demos


class ReplayAgent:
    name = "replay"

    def initial(self, ws: Workspace) -> AgentTurn:
        fields, demos = read_demos(ws.demos, ws.interface())
        if not demos:
            raise ValueError(f"{ws.demos} holds no demonstrations to replay")
        out = ws.policy_dir
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
        shutil.copy(TEMPLATE, out / "policy.py")
        (out / DATA_FILE).write_text(json.dumps({
            "state_fields": fields, "neutral_action": neutral_action().tolist(), "demos": demos}))
        return AgentTurn(transcript=[{
            "step": "write_replay", "demos": len(demos), "steps": [len(d["actions"]) for d in demos],
            "state_fields": fields,
            "how": "open-loop replay of the demo with the nearest start state"
                   + ("" if fields else " (no state field present: always demo 0)")}])

    def improve(self, ws: Workspace) -> AgentTurn:
        return AgentTurn(transcript=[{"step": "improve", "decision": "package unchanged: the replay probe "
                                      "does not revise (its row measures open-loop replay, not tuning)"}])

    def repair(self, ws: Workspace) -> AgentTurn:
        return AgentTurn(transcript=[{"step": "repair", "decision": "package unchanged: the replay probe "
                                      "writes its package once and does not repair it"}])
