"""The render engine behind the cameras: Drake's VTK engine or its GL engine.

Both draw the same scene from the same lights and clear colour (the
scenario's `render_engine` block). They differ in what they need and cost:

  vtk   works without any display (EGL). On the CPU renderer (Mesa llvmpipe)
        it also pays a full-screen anti-aliasing pass on every frame.
  gl    needs an X display: $DISPLAY, or else a private Xvfb that this
        module starts for the process where Xvfb is installed. About half
        the time per 256x256 frame here.
  auto  gl where an X display opens that way, vtk otherwise.

The private Xvfb picks a free display itself (-displayfd), runs in a session
of its own (a Ctrl-C meant for the run does not take it away mid-episode),
and ends when the last client disconnects (-terminate), so it goes with the
process however that ends.

Mesa will not make an EGL context and a GLX context current in one process
(Xlib then ends the process on the spot), so the first engine made fixes
the API for the process: after GL, VTK draws through GLX too; after VTK on
EGL, `auto` stays on VTK and `gl` is refused with a clear error.
"""

from __future__ import annotations

import copy
import os
import select
import shutil
import subprocess

from pydrake.geometry import (
    MakeRenderEngineGl, MakeRenderEngineVtk, RenderEngineGlParams, RenderEngineVtkParams, Rgba)

from showharness_drake.scenario import RENDERERS

_graphics_api: str | None = None   # "EGL" or "GLX", once this process has drawn
_private_xvfb: subprocess.Popen | None = None   # this process's own X server
_xvfb_failure = ""                               # why it could not be started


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
    if api == "GLX" and _display() is None:
        raise RendererUnavailable(
            f"render_engine.backend 'GLX' needs an X display: {_no_display_reason()}")
    params = copy.copy(params)
    params.backend = api
    engine = MakeRenderEngineVtk(params)
    _graphics_api = api
    return engine, "vtk"


def _start_xvfb(timeout: float = 10.0) -> tuple[str | None, str]:
    """(":N", "") for a freshly started Xvfb, or (None, why not)."""
    exe = shutil.which("Xvfb")
    if exe is None:
        return None, "no DISPLAY is set and Xvfb is not installed (apt-get install xvfb)"
    read_end, write_end = os.pipe()
    try:
        try:
            server = subprocess.Popen(
                [exe, "-displayfd", str(write_end), "-nolisten", "tcp", "-terminate",
                 "-screen", "0", "64x64x24"],
                pass_fds=(write_end,), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL, start_new_session=True)
        finally:
            os.close(write_end)
        number = b""
        while not number.endswith(b"\n"):
            ready, _, _ = select.select([read_end], [], [], timeout)
            chunk = os.read(read_end, 16) if ready else b""
            if not chunk:
                server.kill()
                server.wait()
                return None, f"{exe} did not come up within {timeout:g} s"
            number += chunk
    except OSError as e:
        return None, f"{exe} could not be started: {e}"
    finally:
        os.close(read_end)
    global _private_xvfb
    _private_xvfb = server
    return f":{number.decode().strip()}", ""


def _display() -> str | None:
    """$DISPLAY; where none is set, this process's own Xvfb, started the first
    time and then exported as $DISPLAY (where Drake's engines look, and
    which the processes this one starts inherit). None where neither exists."""
    global _xvfb_failure
    if not os.environ.get("DISPLAY") and _private_xvfb is None and not _xvfb_failure:
        display, _xvfb_failure = _start_xvfb()
        if display is not None:
            os.environ["DISPLAY"] = display
    return os.environ.get("DISPLAY") or None


def _no_display_reason() -> str:
    return _xvfb_failure or "no X display"


def make_render_engine(choice: str, params: RenderEngineVtkParams):
    """(engine, "vtk" or "gl") for the scenario's `renderer` choice."""
    global _graphics_api
    if choice not in RENDERERS:
        raise ValueError(f"renderer {choice!r}: choose one of {RENDERERS}")
    if choice == "vtk" or (choice == "auto" and _graphics_api == "EGL"):
        return _make_vtk(params)
    if _graphics_api == "EGL":
        raise RendererUnavailable(
            "renderer 'gl' draws through GLX, but this process already drew through EGL "
            "(a VTK camera); use one renderer per process, or give the VTK cameras "
            "render_engine.backend: GLX")
    display = _display()
    if display is None:
        if choice == "auto":
            return _make_vtk(params)
        raise RendererUnavailable(
            f"renderer 'gl' needs an X display: {_no_display_reason()}; "
            f"or set renderer: vtk")
    try:
        engine = MakeRenderEngineGl(gl_params(params))
    except RuntimeError as e:  # the display does not answer (or has no GLX)
        if choice == "auto":
            return _make_vtk(params)
        hint = ("" if _private_xvfb is not None else
                " Unset DISPLAY to have an Xvfb started for the process, or point it "
                "at a running X server;")
        raise RendererUnavailable(
            f"renderer 'gl' could not open X display {display}: {e}{hint} "
            f"or set renderer: vtk") from None
    _graphics_api = "GLX"
    return engine, "gl"
