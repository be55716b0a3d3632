"""clo: closed-loop robot software written by coding agents."""
import os

# MuJoCo picks its GL backend when first imported: offscreen EGL (Mesa on the CPU) unless the
# user chose one (MUJOCO_GL=osmesa|glfw).
os.environ.setdefault("MUJOCO_GL", "egl")
