"""``mujoco.Renderer`` on one GL context per process (and thread) and image size.

Each episode has its own model (its kitchen), so it needs its own ``MjrContext`` (the model's
meshes and textures on the GL side). A fresh GL context as well, which ``mujoco.Renderer`` makes
for every instance, costs about 0.3 s more per episode with software GL: the first ``MjrContext``
in a context pays for its set-up (0.5-0.6 s against 0.2 s for the next ones, OpenDrawer, EGL on
llvmpipe). :class:`SharedContextRenderer` renders exactly as ``mujoco.Renderer`` does (it is one,
with only its construction and ``close`` changed) on a context kept for the life of the process.
"""
from __future__ import annotations

import atexit
import threading

import mujoco
from mujoco import gl_context

#: (thread, width, height) -> GL context: a context is current in one thread at a time
_contexts: dict[tuple[int, int, int], object] = {}


def _context(width: int, height: int):
    """This thread's GL context for ``width`` x ``height`` images, made current."""
    key = (threading.get_ident(), width, height)
    ctx = _contexts.get(key)
    if ctx is None:
        ctx = gl_context.GLContext(width, height)
        if not _contexts:
            # registered after the GL backend's own exit handler (EGL terminates its display), so
            # it runs first: contexts freed at interpreter shutdown would raise from __del__
            atexit.register(_free_contexts)
        _contexts[key] = ctx
    ctx.make_current()
    return ctx


def _free_contexts() -> None:
    for ctx in list(_contexts.values()):
        ctx.free()
    _contexts.clear()


class SharedContextRenderer(mujoco.Renderer):
    """``mujoco.Renderer(model, height, width)`` without a GL context of its own.

    The body of ``mujoco.Renderer.__init__`` (MuJoCo 3.3.7, pinned), with the process's context
    for this size in place of a new one; ``close`` frees the model's ``MjrContext`` and leaves the
    GL context for the next renderer. ``tests/test_renderer.py`` checks the images against
    ``mujoco.Renderer``'s.
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int, max_geom: int = 10000) -> None:
        offscreen = model.vis.global_
        if width > offscreen.offwidth or height > offscreen.offheight:
            raise ValueError(f"image {width}x{height} is larger than the model's offscreen framebuffer "
                             f"{offscreen.offwidth}x{offscreen.offheight}: raise <visual><global "
                             "offwidth=... offheight=...> in the model XML, or ask for smaller images")
        self._width, self._height, self._model = width, height, model
        self._scene = mujoco.MjvScene(model=model, maxgeom=max_geom)
        self._scene_option = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._gl_context = _context(width, height) if gl_context.GLContext is not None else None
        self._mjr_context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr_context)
        self._mjr_context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._depth_rendering = False
        self._segmentation_rendering = False

    def close(self) -> None:
        """Free this model's GL resources (in the shared context, which stays)."""
        if getattr(self, "_mjr_context", None) is not None:  # None too when __init__ raised
            if any(ctx is self._gl_context for ctx in _contexts.values()):  # not freed at exit
                self._gl_context.make_current()
            self._mjr_context.free()
        self._mjr_context = None
        self._gl_context = None
