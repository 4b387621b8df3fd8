"""Offscreen camera images through ``mujoco.Renderer``: EGL, else OSMesa; shadows off; tiled.

Orientation: an image's row 0 is the top of the camera's view (the sky), as
in any image file. MuJoCo's Renderer has returned images in that order since
the official bindings replaced mujoco-py (which returned them upside down);
rather than trust one version, the orientation is measured once per process
on a scene whose top is red and bottom is blue, and images are flipped if it
comes out the other way (:func:`needs_flip`). tests/robots checks the result.
"""

from __future__ import annotations

import os
import sys

import mujoco
import numpy as np

from ..diagnostics import Diagnostic, NSpecError

_FLIP: bool | None = None

PROBE_SCENE = """
<mujoco>
  <visual><headlight ambient="1 1 1" diffuse="0 0 0"/></visual>
  <worldbody>
    <geom type="box" pos="0 2 1.5" size="4 0.1 1.5" rgba="1 0 0 1"/>
    <geom type="box" pos="0 2 -1.5" size="4 0.1 1.5" rgba="0 0 1 1"/>
    <camera name="eye" pos="0 0 0" xyaxes="1 0 0 0 0 1" fovy="90"/>
  </worldbody>
</mujoco>
"""


def _use(backend: str) -> None:
    """Point mujoco's renderer at another GL backend ("egl" or "osmesa")."""
    from mujoco.rendering.classic import gl_context

    os.environ["MUJOCO_GL"] = backend
    os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    module = __import__(f"mujoco.{backend}", fromlist=["GLContext"])  # ImportError without the library
    gl_context.GLContext = module.GLContext


def renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A Renderer with shadows and reflections off; EGL first, then OSMesa."""
    vis = model.vis.global_
    vis.offwidth, vis.offheight = max(vis.offwidth, width), max(vis.offheight, height)
    samples = model.vis.quality.offsamples
    if max(height, width) <= 128:  # network-sized images: no multisampling (3x faster with software GL)
        model.vis.quality.offsamples = 0
    try:
        r = _make(model, height, width)
    finally:
        model.vis.quality.offsamples = samples
    r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    return r


def _make(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """The backend mujoco chose at import (EGL when nspec.robots was imported first), then EGL, then OSMesa."""
    from mujoco.rendering.classic import gl_context

    chosen = getattr(gl_context, "_MUJOCO_GL", "") or "glfw"  # what mujoco picked when it was imported
    order: tuple = (None, "egl", "osmesa")
    if chosen == "glfw" and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        order = ("egl", "osmesa")  # mujoco was imported before nspec.robots: a failed GLFW start can abort
    failures = []
    for backend in order:
        if backend == chosen:
            continue
        try:
            if backend is not None:
                _use(backend)
            return mujoco.Renderer(model, height, width)
        except Exception as e:  # noqa: BLE001 - any GL start-up failure, reported below
            failures.append(f"{backend or chosen}: {e}")
    raise NSpecError([Diagnostic(
        "NS500", "offscreen rendering is unavailable",
        notes=(*failures, "install EGL drivers, or OSMesa (apt-get install libosmesa6), or set MUJOCO_GL"))])


def needs_flip() -> bool:
    """Whether this mujoco returns images bottom row first (measured once)."""
    global _FLIP
    if _FLIP is None:
        model = mujoco.MjModel.from_xml_string(PROBE_SCENE)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        with renderer(model, 16, 16) as r:
            r.update_scene(data, camera="eye")
            img = r.render().astype(int)
        top, bottom = img[2, 8], img[13, 8]
        _FLIP = bool(top[2] > top[0] and bottom[0] > bottom[2])  # blue (the floor side) on top: upside down
    return _FLIP


class Cameras:
    """Renders groups of cameras of one model, each (h, w), tiled left to right."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self.flip = needs_flip()

    def render(self, data: mujoco.MjData, cameras, size: tuple[int, int]) -> np.ndarray:
        h, w = size
        r = self._renderers.get((h, w))
        if r is None:
            r = self._renderers[(h, w)] = renderer(self.model, h, w)
        out = np.empty((h, w * len(cameras), 3), np.uint8)
        for k, cam in enumerate(cameras):
            r.update_scene(data, camera=cam)
            img = r.render()
            out[:, k * w:(k + 1) * w] = img[::-1] if self.flip else img
        return out

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
