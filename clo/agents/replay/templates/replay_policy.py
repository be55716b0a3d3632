"""Open-loop replay of the demonstration whose initial robot state is nearest (model=replay).

Written by clo's difficulty probe, not by a coding model. At reset it compares the first
observation's state fields (``replay.json`` names them: the robot-state fields the obs option
gives) with each demonstration's first observation and picks the nearest (Euclidean distance
over the concatenated fields; demo 0 when no state field is present). Then it sends that
demonstration's actions one per step whatever it observes, and the neutral action after the last.
"""
import json
import os

import numpy as np

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "replay.json")


def state_vector(obs, fields):
    """The named fields of an observation, flattened into one vector."""
    return np.concatenate([np.asarray(obs[name], dtype=float).ravel() for name in fields]) if fields \
        else np.zeros(0)


def nearest(start_states, state):
    """Index of the row of ``start_states`` nearest ``state`` (0 when there is nothing to compare)."""
    if state.size == 0:
        return 0
    return int(np.argmin([np.linalg.norm(np.asarray(s, dtype=float) - state) for s in start_states]))


class Policy:
    def __init__(self, interface):
        self.interface = interface
        with open(DATA) as f:
            data = json.load(f)
        self.fields = data["state_fields"]
        self.names = [d["name"] for d in data["demos"]]
        self.start_states = [d["start_state"] for d in data["demos"]]
        self.actions = [np.asarray(d["actions"], dtype=float) for d in data["demos"]]
        self.neutral = np.asarray(data["neutral_action"], dtype=float)

    def reset(self, obs):
        self.chosen = nearest(self.start_states, state_vector(obs, self.fields))
        self.t = 0
        self.phase = f"replay {self.names[self.chosen]}"

    def act(self, obs):
        actions = self.actions[self.chosen]
        if self.t < len(actions):
            action = actions[self.t]
            self.phase = f"replay {self.names[self.chosen]}"
        else:
            action = self.neutral
            self.phase = f"hold after {self.names[self.chosen]}"
        self.t += 1
        return action.copy()
