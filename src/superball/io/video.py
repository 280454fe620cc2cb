"""Offscreen rendering (MuJoCo renderer, EGL/OSMesa) to frames and MP4 (imageio-ffmpeg)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from superball.errors import UserError


class RenderUnavailable(UserError):
    """No OpenGL context could be made; the message says what to install or set."""


class Camera:
    """A camera that follows the robot's centre of mass."""

    def __init__(self, sim, width: int = 640, height: int = 480, distance: float = 5.0):
        os.environ.setdefault("MUJOCO_GL", "egl")
        import mujoco

        self._mj, self.sim = mujoco, sim
        try:
            self.renderer = mujoco.Renderer(sim.model, height, width)
        except Exception as e:  # the GL back-ends raise several types
            raise RenderUnavailable(
                f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')} ({e}). "
                "Install an OpenGL back-end (Debian: libegl1 for egl, libosmesa6 for osmesa) and set "
                "MUJOCO_GL=egl or MUJOCO_GL=osmesa, or run without --video."
            ) from None
        self.cam = mujoco.MjvCamera()
        self.cam.distance, self.cam.azimuth, self.cam.elevation = distance, 120.0, -25.0

    def frame(self) -> np.ndarray:
        """(height, width, 3) uint8 image of the current state."""
        self.cam.lookat[:] = self.sim.com()
        self.renderer.update_scene(self.sim.data, self.cam)
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


class VideoWriter:
    """Collects frames from a :class:`Camera` and writes an H.264 MP4."""

    def __init__(self, path: str | Path, sim, fps: int = 10, width: int = 640, height: int = 480):
        import imageio.v2 as imageio

        self.camera = Camera(sim, width, height)
        self._writer = imageio.get_writer(str(path), fps=fps, codec="libx264", quality=7, macro_block_size=16)

    def capture(self) -> None:
        self._writer.append_data(self.camera.frame())

    def close(self) -> None:
        self._writer.close()
        self.camera.close()
