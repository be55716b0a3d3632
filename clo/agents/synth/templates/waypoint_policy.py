"""__DOCSTRING__"""
import numpy as np

from perception import locate, quat_to_mat, rotation_to, world_to_base

# ---------------------------------------------------------------- parameters (revised by the agent)
PARAMS = __PARAMS__

POS_SCALE = 0.05  # metres per unit of position action (interface: +-1 -> +-0.05 m)
ROT_SCALE = 0.5   # radians per unit of rotation action


class Policy:
    """Phases in order; each moves the end effector to a waypoint relative to a perceived target."""

    def __init__(self, interface):
        self.interface = interface
        self.programs = [PARAMS] + PARAMS.get("alternatives", [])

    def reset(self, obs):
        self.index = 0
        self.targets = None
        self.unseen = set()
        self.recent = []
        self.steps_in_phase = 0
        self.drive_steps = 0
        self.attempt = 0
        self.base0 = np.asarray(obs["robot0_base_pos"], dtype=float)
        # the arm base's frame at step 0: every offset and orientation in PARAMS is written in it
        self.frame = quat_to_mat(obs["robot0_base_quat"])
        self.phases = PARAMS["phases"]
        self.phase = self.phases[0]["name"]

    # ------------------------------------------------------------ perception
    def find_targets(self, obs, targets):
        """Locate each target in the observation, near where the demos had it; returns the
        positions and the indices of those not seen (placed where the demos had them)."""
        base = np.asarray(obs["robot0_base_pos"], dtype=float)
        found, unseen = [], set()
        for i, t in enumerate(targets):
            prior = base + self.frame @ np.asarray(t["from_base"])
            # Labels name the target exactly; colours are searched near the prior first.
            near = None if t["spec"]["mode"] == "label" else prior
            pos = locate(obs, t["spec"], prior=near, radius=t["search_radius"], z_prior=prior[2], choose_near=prior)
            if pos is None and near is not None:
                pos = locate(obs, t["spec"], z_prior=prior[2], choose_near=prior)
            if pos is None and t["spec"]["mode"] == "label" and t["spec"].get("part"):
                pos = self.by_part_word(obs, t["spec"], prior)
            if pos is None:  # not visible: fall back to where the demos had it relative to the base
                pos = prior
                if t["spec"]["mode"] != "none":
                    unseen.add(i)
            found.append(np.asarray(pos, dtype=float))
        return found, unseen

    @staticmethod
    def by_part_word(obs, spec, prior):
        """A labelled target not in view under its part name ("handle_knob"): the nearest part to
        the prior named by one word of it ("handle", "knob": another variant of the same part)."""
        found = [p for word in spec["part"].split("_") if len(word) > 2 and word != spec["part"]
                 for p in [locate(obs, dict(spec, part=word), z_prior=prior[2], choose_near=prior)] if p is not None]
        return min(found, key=lambda p: np.linalg.norm(p - prior)) if found else None

    def choose_program(self, obs):
        """The phase program whose targets are in view: programs whose targets only their own demos
        showed come first, then the main one (the largest demo cluster), then the others."""
        order = sorted(range(len(self.programs)), key=lambda i: (not self.programs[i].get("exclusive"), i))
        tried = {}
        for i in order:
            tried[i] = self.find_targets(obs, self.programs[i]["targets"])
            if not tried[i][1]:
                return (self.programs[i], *tried[i])
        return (PARAMS, *tried[0])  # none fully in view: the main program, as it perceived its targets

    # ------------------------------------------------------------ control
    def stalled(self, eef):
        window = PARAMS["stall_window"]
        self.recent = (self.recent + [eef])[-window:]
        return len(self.recent) == window and np.linalg.norm(self.recent[-1] - self.recent[0]) < PARAMS["stall_tol"]

    def goal(self, index):
        phase = self.phases[index]
        goal = self.targets[phase["target"]] + self.frame @ np.asarray(phase["offset"])
        if phase["extend"] and index > 0:  # go further along the direction of approach
            direction = goal - self.goal(index - 1)
            norm = np.linalg.norm(direction)
            if norm > 1e-6:
                goal = goal + direction / norm * phase["extend"]
        return goal

    def base_need(self, obs, goal):
        """How far the base must still drive (controller frame: forward, sideways) to bring the
        waypoint within the reach the demos showed; zero when PARAMS has no "drive" block."""
        drive = PARAMS.get("drive")
        if not drive:
            return np.zeros(2)
        base = np.asarray(obs["robot0_base_pos"], dtype=float)
        e = world_to_base(obs, goal - base)  # x forward, y sideways
        travelled = world_to_base(obs, base - self.base0)[0]
        forward = max(0.0, min(e[0] - drive["reach"], drive["forward_max"] - travelled))
        room = np.sqrt(max(drive["reach"] ** 2 - (e[0] - forward) ** 2, 0.0))
        return np.array([forward, np.sign(e[1]) * max(0.0, abs(e[1]) - room)])

    def done_with(self, phase, eef, goal, obs):
        if phase["hold"]:  # wait for the gripper to close or open
            return self.steps_in_phase >= phase["max_steps"]
        if phase.get("until_contact"):  # the demos acted on first touch: push on until contact
            return obs["contact_gripper"] or self.stalled(eef) or self.steps_in_phase > phase["max_steps"]
        reached = np.linalg.norm(goal - eef) < phase["tol"]
        return reached or self.stalled(eef) or self.steps_in_phase > phase["max_steps"]

    def act(self, obs):
        if self.targets is None:
            program, self.targets, self.unseen = self.choose_program(obs)
            self.phases = program["phases"]
        eef = np.asarray(obs["robot0_eef_pos"], dtype=float)
        phase = self.phases[self.index]
        goal = self.goal(self.index)
        action = np.zeros(12)
        action[11] = -1.0  # arm mode: base velocities still drive the base, the arm holds its pose
        need = np.zeros(2) if phase["hold"] else self.base_need(obs, goal)
        if np.abs(need).max() > 0.01 and self.drive_steps < PARAMS["drive"]["max_steps"]:
            # the waypoint is beyond the arm's demonstrated reach: drive the base first
            self.drive_steps += 1
            self.recent = []
            action[7:9] = np.where(np.abs(need) > 0.01, np.sign(need) * PARAMS["drive"]["speed"], 0.0)
            action[6] = phase["gripper"]
            self.phase = f"{phase['name']} (driving)"
            return action
        self.steps_in_phase += 1
        done = self.done_with(phase, eef, goal, obs)
        if done and self.index == len(self.phases) - 1 and self.attempt < PARAMS.get("retries", 0):
            # the last phase is done and the episode goes on, so the task is not: perceive the
            # targets again, where they are now, and start over
            self.attempt += 1
            self.index, self.targets = 0, None
            self.recent, self.steps_in_phase, self.drive_steps = [], 0, 0
            return self.act(obs)
        if self.index < len(self.phases) - 1 and done:
            self.index += 1
            self.recent, self.steps_in_phase, self.drive_steps = [], 0, 0
            phase = self.phases[self.index]
            goal = self.goal(self.index)
        # the label (kept in the episode trace) says how far the waypoint still is, and how far
        # it is from the arm base horizontally: Train feedback can tell an unreachable one
        base = np.asarray(obs["robot0_base_pos"], dtype=float)
        self.phase = (phase["name"] + (" (target_not_seen)" if phase["target"] in self.unseen else "")
                      + (f" (attempt {self.attempt + 1})" if self.attempt else "")
                      + f" [go {np.linalg.norm(goal - eef):.3f} base {np.linalg.norm((goal - base)[:2]):.3f}]")
        delta = world_to_base(obs, goal - eef)
        action[0:3] = np.clip(phase["gain"] * delta / POS_SCALE, -phase["max_speed"], phase["max_speed"])
        if phase.get("quat") is not None:  # hold the demonstrated gripper orientation
            goal_rot = self.frame @ quat_to_mat(phase["quat"])
            action[3:6] = np.clip(PARAMS["rot_gain"] * rotation_to(obs, goal_rot) / ROT_SCALE, -0.5, 0.5)
        action[6] = phase["gripper"]
        return action
