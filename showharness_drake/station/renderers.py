"""The render engine behind the cameras: Drake's VTK engine or its GL engine.

Both draw the same scene from the same lights and clear colour (the
scenario's `render_engine` block). They differ in what they need and cost:

  vtk   works without any display (EGL). On the CPU renderer (Mesa llvmpipe)
        it also pays a full-screen anti-aliasing pass on every frame.
  gl    needs an X display (a desktop, or Xvfb on a headless machine: run
        under `xvfb-run -a`). About half the time per 256x256 frame here.
  auto  gl where an X display opens, vtk otherwise.

Mesa will not make an EGL context and a GLX context current in one process
(Xlib then ends the process on the spot), so the first engine made fixes
the API for the process: after GL, VTK draws through GLX too; after VTK on
EGL, `auto` stays on VTK and `gl` is refused with a clear error.
"""

from __future__ import annotations

import copy
import os

from pydrake.geometry import (
    MakeRenderEngineGl, MakeRenderEngineVtk, RenderEngineGlParams, RenderEngineVtkParams, Rgba)

from showharness_drake.scenario import RENDERERS

_graphics_api: str | None = None   # "EGL" or "GLX", once this process has drawn


class RendererUnavailable(RuntimeError):
    pass


def gl_params(vtk: RenderEngineVtkParams) -> RenderEngineGlParams:
    params = RenderEngineGlParams()
    params.default_clear_color = Rgba(*vtk.default_clear_color)
    params.lights = list(vtk.lights)
    if vtk.default_diffuse is not None:
        params.default_diffuse = Rgba(*vtk.default_diffuse)
    return params


def _make_vtk(params: RenderEngineVtkParams):
    global _graphics_api
    api = params.backend or _graphics_api or "EGL"
    if _graphics_api is not None and api != _graphics_api:
        raise RendererUnavailable(
            f"render_engine.backend {api!r}: this process already draws through "
            f"{_graphics_api}, and Mesa cannot use EGL and GLX in one process")
    params = copy.copy(params)
    params.backend = api
    engine = MakeRenderEngineVtk(params)
    _graphics_api = api
    return engine, "vtk"


def make_render_engine(choice: str, params: RenderEngineVtkParams):
    """(engine, "vtk" or "gl") for the scenario's `renderer` choice."""
    global _graphics_api
    if choice not in RENDERERS:
        raise ValueError(f"renderer {choice!r}: choose one of {RENDERERS}")
    if choice == "vtk" or (choice == "auto" and (
            not os.environ.get("DISPLAY") or _graphics_api == "EGL")):
        return _make_vtk(params)
    if _graphics_api == "EGL":
        raise RendererUnavailable(
            "renderer 'gl' draws through GLX, but this process already drew through EGL "
            "(a VTK camera); use one renderer per process, or give the VTK cameras "
            "render_engine.backend: GLX")
    try:
        engine = MakeRenderEngineGl(gl_params(params))
    except RuntimeError as e:  # no X display (Drake says which DISPLAY it tried)
        if choice == "auto":
            return _make_vtk(params)
        raise RendererUnavailable(
            f"renderer 'gl' needs an X display: {e} Run under `xvfb-run -a` on a headless "
            f"machine, or set renderer: vtk.") from None
    _graphics_api = "GLX"
    return engine, "gl"
