"""__DOCSTRING__"""
import numpy as np

from perception import locate, world_to_base

# ---------------------------------------------------------------- parameters (revised by the agent)
PARAMS = __PARAMS__

POS_SCALE = 0.05  # metres per unit of position action (interface: +-1 -> +-0.05 m)


class Policy:
    """Phases in order; each moves the end effector to a waypoint relative to the perceived target."""

    def __init__(self, interface):
        self.interface = interface
        self.phases = PARAMS["phases"]

    def reset(self, obs):
        self.index = 0
        self.target = None
        self.recent = []
        self.steps_in_phase = 0
        self.phase = self.phases[0]["name"]
        self.target_seen = True

    # ------------------------------------------------------------ perception
    def find_target(self, obs):
        """Locate the target once, from the first observation that shows it."""
        perceive = PARAMS["target"]["mode"] != "none"
        found = locate(obs, PARAMS["target"], z_prior=PARAMS["target_z_prior"]) if perceive else None
        if found is None:
            # Not visible: fall back to where the demos had it relative to the robot base.
            found = np.asarray(obs["robot0_base_pos"]) + np.asarray(PARAMS["target_from_base"])
            self.target_seen = not perceive
        return np.asarray(found, dtype=float)

    # ------------------------------------------------------------ control
    def stalled(self, eef):
        window = PARAMS["stall_window"]
        self.recent = (self.recent + [eef])[-window:]
        return len(self.recent) == window and np.linalg.norm(self.recent[-1] - self.recent[0]) < PARAMS["stall_tol"]

    def goal(self, phase):
        goal = self.target + np.asarray(phase["offset"])
        if phase.get("extend", 0.0) and self.index > 0:
            prev = self.target + np.asarray(self.phases[self.index - 1]["offset"])
            direction = goal - prev
            norm = np.linalg.norm(direction)
            if norm > 1e-6:
                goal = goal + direction / norm * phase["extend"]
        return goal

    def act(self, obs):
        if self.target is None:
            self.target = self.find_target(obs)
        eef = np.asarray(obs["robot0_eef_pos"], dtype=float)
        phase = self.phases[self.index]
        goal = self.goal(phase)
        last = self.index == len(self.phases) - 1
        self.steps_in_phase += 1
        reached = np.linalg.norm(goal - eef) < phase["tol"]
        if not last and (reached or self.stalled(eef) or self.steps_in_phase > phase["max_steps"]):
            self.index += 1
            self.recent, self.steps_in_phase = [], 0
            phase = self.phases[self.index]
            goal = self.goal(phase)
        self.phase = phase["name"] if self.target_seen else phase["name"] + " (target_not_seen)"
        delta = world_to_base(obs, goal - eef)
        action = np.zeros(12)
        action[0:3] = np.clip(phase["gain"] * delta / POS_SCALE, -phase["max_speed"], phase["max_speed"])
        action[6] = phase["gripper"]
        action[11] = -1.0  # arm mode; the base stays put
        return action
