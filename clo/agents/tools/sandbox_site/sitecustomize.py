"""Loaded by every Python an agent's bash command starts in the sandbox (first on PYTHONPATH):
the run_python import guard, so that the agent inspects demos with numpy/h5py and does not
simulate (a guard for the protocol, not a security boundary; the sandbox is)."""
import sys


class _Blocker:
    BLOCKED = ("mujoco", "robosuite", "robocasa", "mink", "dm_control", "clo", "litellm", "openai")

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.BLOCKED:
            raise ImportError(f"importing {name!r} is not allowed in the agent's sandbox (no simulator, "
                              "no network); inspect the demos with numpy/h5py instead")
        return None


sys.meta_path.insert(0, _Blocker())
