"""Off-screen frames of a world through `mujoco.Renderer` (what `env.render()` returns).

MuJoCo picks its OpenGL back end once, when `mujoco` is first imported, from `MUJOCO_GL`.
iso-mj sets `MUJOCO_GL=disable` by default (`iso_mj.sim.world`: most runs never draw, and
probing a display warns on headless machines), so to render, start Python with
`MUJOCO_GL=egl` (headless, GPU or Mesa) or `glfw` / `osmesa`; `iso-mj record --video` sets
egl itself. Without a back end, `OverviewRenderer` raises `RenderError` saying so.

The camera is a free camera straight above the arena's centre, far enough that the whole
square arena and its walls fill the frame: +x to the right, +y up, as a map. Shadows,
reflections and multisampling are off: from above they add little, and on a machine
without a GPU (Mesa's software EGL) they make a 480 x 480 frame about ten times slower
(0.85 s against 0.08 s measured here).
"""

from __future__ import annotations

import math
import os

import mujoco
import numpy as np

DEFAULT_SIZE = (480, 480)  # (height, width): a square arena in a square frame
_MARGIN = 1.08  # the arena's half-side (walls included) times this fills half the frame
_WALL = 0.2  # the walls' thickness outside the floor (iso_mj.sim.world.make_arena)


class RenderError(RuntimeError):
    """No frame can be drawn here (no OpenGL back end, or a bad frame size); says what to do."""


def gl_backend() -> str | None:
    """The OpenGL back end MuJoCo loaded (`MUJOCO_GL` at its import), or None if it has none."""
    from mujoco.rendering.classic import gl_context

    if getattr(gl_context, "GLContext", None) is None:
        return None
    return os.environ.get("MUJOCO_GL", "") or "glfw"


def overview_camera(model: mujoco.MjModel, arena_size: float) -> mujoco.MjvCamera:
    """A free camera looking straight down on a square arena of side `arena_size` (m)."""
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = (0.0, 0.0, 0.0)
    camera.azimuth = 90.0  # +y up in the image
    camera.elevation = -90.0
    half_fov = math.radians(float(model.vis.global_.fovy)) / 2.0
    camera.distance = _MARGIN * (arena_size / 2.0 + _WALL) / math.tan(half_fov)
    return camera


class OverviewRenderer:
    """(H, W, 3) uint8 frames of `data` from `overview_camera`; the GL context is made on the
    first frame and freed by `close()` (idempotent)."""

    def __init__(self, model: mujoco.MjModel, arena_size: float, size: tuple[int, int] = DEFAULT_SIZE):
        height, width = size
        if not (isinstance(height, int) and isinstance(width, int) and 16 <= height <= 4096 and 16 <= width <= 4096):
            raise RenderError(f"render size must be two whole numbers of pixels (height, width), each in [16, 4096]; got {size}")
        self.model, self.size = model, (height, width)
        self.camera = overview_camera(model, arena_size)
        self._renderer: mujoco.Renderer | None = None

    def render(self, data: mujoco.MjData) -> np.ndarray:
        if self._renderer is None:
            self._renderer = self._open()
        self._renderer.update_scene(data, camera=self.camera)
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        return self._renderer.render()

    def _open(self) -> mujoco.Renderer:
        if gl_backend() is None:
            raise RenderError(
                f"cannot render: MuJoCo has no OpenGL back end (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} when "
                "mujoco was imported); start Python with MUJOCO_GL=egl (headless) or glfw, before anything imports mujoco"
            )
        height, width = self.size
        # The off-screen buffer is the model's <visual><global offwidth/offheight> (640 x 480 in
        # assets/arena.xml); grow it for larger frames rather than refuse them.
        vis = self.model.vis.global_
        vis.offwidth, vis.offheight = max(vis.offwidth, width), max(vis.offheight, height)
        self.model.vis.quality.offsamples = 0
        try:
            return mujoco.Renderer(self.model, height=height, width=width)
        except Exception as error:  # EGL without a usable device, a display that went away, ...
            raise RenderError(f"cannot render with MUJOCO_GL={gl_backend()!r}: {type(error).__name__}: {error}") from error

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
