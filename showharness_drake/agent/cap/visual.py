"""`perception=visual` for the code-as-policy agent: locate(name) from a view.

The VLM's own locator call on the agent camera's frame names the object's
pixel, a point in 0..1000 image coordinates from the top-left corner (the
convention of the target_bbox cue, tasks/cues.py, and the Visual Prompt
plugin), answered as JSON under a schema where the provider decodes under one.
The camera's depth image at that pixel, through the camera model (the
pinhole intrinsics of the scenario's CameraConfig and the camera's fixed
world pose), gives the 3-D point: the object's visible surface where the
locator pointed, in the world frame the CaP API moves in. A pixel off the
image, a depth hole (inf, 0, NaN) or an answer that is no point is a
LocateError, which the policy raises inside the program with its reason.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.sensors import CameraConfig

from showharness_drake.agent.backends.base import ModelRequest, extract_json_object
from showharness_drake.agent.prompting import prompt_sections, render
from showharness_drake.agent.vlm_policy import call_model

SCALE = 1000              # the locator's image coordinates run 0..SCALE on each side
LOCATOR_SCHEMA = {
    "type": "object",
    "properties": {"point": {"type": ["array", "null"], "items": {"type": "number"}}},
    "required": ["point"], "additionalProperties": False}


class CameraModelError(ValueError):
    """A camera visual perception cannot turn pixels into points with."""


class LocateError(ValueError):
    """locate() found no point (the program sees the message)."""


@dataclasses.dataclass(frozen=True)
class CameraModel:
    """A fixed pinhole camera: pixel (u, v) and its depth z -> a world point."""

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    X_WC: RigidTransform     # the depth camera's frame (+z along the optical axis) in the world

    @classmethod
    def of(cls, camera: CameraConfig) -> "CameraModel":
        if camera.X_PB.base_frame not in (None, "world"):
            raise CameraModelError(
                f"camera {camera.name!r} rides on {camera.X_PB.base_frame!r}: visual perception "
                "needs a fixed reference camera (its world pose is the camera model's)")
        X_BC, X_BD = (X.GetDeterministicValue() for X in (camera.X_BC, camera.X_BD))
        if not X_BC.IsNearlyEqualTo(X_BD, 1e-9):
            raise CameraModelError(
                f"camera {camera.name!r}: its depth frame X_BD is not its colour frame X_BC, so "
                "a pixel of the colour image is not the same pixel of the depth image")
        cx, cy = camera.principal_point()
        return cls(camera.name, camera.width, camera.height, camera.focal_x(), camera.focal_y(),
                   float(cx), float(cy), camera.X_PB.GetDeterministicValue() @ X_BD)

    def pixel(self, point) -> tuple[int, int]:
        """The pixel (column, row) holding a 0..1000 image point (x right, y down;
        0 and 1000 are the image's edges, as the cue scales u / width * 1000)."""
        x, y = point
        if not (0 <= x <= SCALE and 0 <= y <= SCALE):
            raise LocateError(f"the point [{x:g}, {y:g}] is off the {self.name} image "
                              f"(0..{SCALE} on each side)")
        u = min(math.floor(x / SCALE * self.width), self.width - 1)
        v = min(math.floor(y / SCALE * self.height), self.height - 1)
        return int(u), int(v)

    def deproject(self, u: float, v: float, z: float) -> np.ndarray:
        """The world point at depth z (m, along the optical axis) on the ray of
        image point (u, v), in pixels from the image's top-left corner."""
        p_C = np.array([(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z])
        return self.X_WC @ p_C

    def point_at(self, u: int, v: int, z: float) -> np.ndarray:
        """The world point that pixel (u, v) of the depth image, holding z, shows.
        Drake's render engines (GL and VTK alike) draw pixel (i, j) along the
        ray of (i + 0.5, j + 0.5), with the principal point (cx, cy) as
        CameraConfig gives it: the rendered table comes back flat so, 2-5 mm
        off at the agentview's far rows with the ray of (i, j)."""
        return self.deproject(u + 0.5, v + 0.5, z)


def parse_point(answer) -> tuple[float, float] | None:
    """The locator's {"point": [x, y]} (None: {"point": null}, not visible)."""
    if not isinstance(answer, dict) or "point" not in answer:
        raise LocateError(f"the locator's answer {_short(answer)} is not "
                          '{"point": [x, y]} or {"point": null}')
    point = answer["point"]
    if point is None:
        return None
    try:
        if (not isinstance(point, (list, tuple)) or len(point) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in point)):
            raise ValueError
        x, y = float(point[0]), float(point[1])     # a 400-digit integer overflows here
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError
    except (ValueError, OverflowError):
        raise LocateError(f"the locator's point {_short(point)} is not [x, y], "
                          "two finite numbers") from None
    return x, y


def depth_at(depth: np.ndarray | None, camera: CameraModel, u: int, v: int) -> float:
    if depth is None:
        raise LocateError(f"no depth image of {camera.name} came with this observation")
    if depth.shape[:2] != (camera.height, camera.width):
        raise LocateError(f"the {camera.name} depth image is {depth.shape[1]}x{depth.shape[0]}, "
                          f"the camera model {camera.width}x{camera.height}")
    z = float(depth[v, u])
    if math.isfinite(z) and z > 0:
        return z
    why = ("beyond the camera's depth range" if z == math.inf else
           "nearer than the camera's depth range" if z == 0 else "no depth")
    raise LocateError(f"the depth at pixel ({u}, {v}) of {camera.name} is a hole ({z}: {why})")


class VisualLocator:
    """locate(name) in visual mode: one locator call, then depth through the camera."""

    def __init__(self, backend, camera: CameraModel, max_tokens: int, effort: str | None = None):
        self.backend, self.camera = backend, camera
        self.max_tokens, self.effort = max_tokens, effort

    def prompt(self, task: str, name: str) -> str:
        return render(prompt_sections("cap_locate")["locator"],
                      {"task": task, "name": name, "view": self.camera.name})

    def locate(self, obs, name: str, answered, call_log) -> tuple[list[float], dict]:
        """(world point, what the row shows); a LocateError says why there is none.
        `answered(result)` counts the model's answer, `call_log` takes the call's
        record. A BackendError (the model never answered) passes through."""
        image = obs.images.get(self.camera.name)
        if image is None:
            raise LocateError(f"the {self.camera.name} view is not among this observation's "
                              f"{sorted(obs.images)}")
        request = ModelRequest(role="cap_locate", prompt=self.prompt(obs.task, name),
                               images=((self.camera.name, image),), effort=self.effort,
                               max_tokens=self.max_tokens, response="json",
                               json_schema=LOCATOR_SCHEMA)
        result, record = call_model(self.backend, request, obs.step)
        answered(result)
        answer = extract_json_object(result.text or "")
        record.update(name=name, parsed=answer)
        try:
            point = parse_point(answer)
            if point is None:
                raise LocateError(f"the locator did not find it in the {self.camera.name} image")
            u, v = self.camera.pixel(point)
            z = depth_at(obs.depth.get(self.camera.name), self.camera, u, v)
        except LocateError as e:
            record.update(problem=str(e))
            call_log(record)
            raise
        world = [float(c) for c in self.camera.point_at(u, v, z)]
        record.update(pixel=[u, v], depth=round(z, 4), point=[round(c, 4) for c in world])
        call_log(record)
        return world, {"view": self.camera.name, "image_point": list(point), "pixel": [u, v],
                       "depth": round(z, 4)}


def _short(value, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."
