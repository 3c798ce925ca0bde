"""The code-as-policy agent (`--policy cap`), in the manner of CaP-X.

The VLM is shown the instruction, the views and the API reference
(prompts/cap.txt) and answers with a Python program. The program runs in
the sandbox (sandbox.py) while the episode runs: each primitive it calls
becomes the harness's own semantic units, one unit per decision step
(move_to / move_by: MV_* units along each axis, no longer than the
embodiment's per-step limit; rotate: ROTATE units of the rotation step;
grasp / release: GRASP / RELEASE; done: DONE), so every motion passes the
interpreter's safety projection like any other policy's. A unit the
interpreter blocked (or the arm did not follow) raises inside the program
with the interpreter's reason. When a program ends without done() (or is
refused, or fails), the row says how and the next decision asks for
another program with the new views, up to `max_turns` programs.

Perception: `privileged` answers locate(name) from the simulator's body
poses (Observation.privileged, as the oracle reads them), the upper bound
of CaP-X. `visual` asks the VLM's own locator for the object's pixel in the
reference view and turns the camera's depth there into a point (visual.py):
no ground truth, and the station renders that camera's depth for it.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

from showharness_drake.actions import MOVE_DIRECTIONS, Action, Unit, single
from showharness_drake.agent.backends.base import BackendError, ModelRequest
from showharness_drake.agent.backends.usage import UsageMeter
from showharness_drake.agent.cap.sandbox import (
    Call, End, ProgramRejected, ProgramRun, SandboxLimits, check_program)
from showharness_drake.agent.cap.visual import CameraModel, LocateError, VisualLocator
from showharness_drake.agent.policy import Decision, Observation, Policy
from showharness_drake.agent.prompting import prompt_sections, prompt_text, render
from showharness_drake.agent.representation import BEFORE_SUFFIX
from showharness_drake.agent.vlm_policy import call_model
from showharness_drake.embodiment import EmbodimentSpec

API = ("locate", "move_to", "move_by", "rotate", "grasp", "release", "done")
PERCEPTION = ("privileged", "visual")
_ARITY = {"locate": 1, "move_to": 3, "move_by": 3, "rotate": 2, "grasp": 0, "release": 0,
          "done": 0}
_FENCE = re.compile(r"```(?:python|py)?[ \t]*\n(.*?)```", re.DOTALL)
MIN_MOVE = 1e-4           # m along an axis: less is no unit


class CapError(ValueError):
    """Options the code-as-policy agent cannot take."""


class _Refused(Exception):
    """A primitive the policy refuses before any unit (the program sees the message)."""


@dataclasses.dataclass(frozen=True)
class CapOptions:
    perception: str = "privileged"
    max_turns: int = 3               # programs per episode (CaP-X's multi-turn tiers)
    reference_view: str = "agentview"
    effort: str | None = None
    max_tokens: int = 2048
    limits: SandboxLimits = SandboxLimits()

    def check(self) -> None:
        if self.perception not in PERCEPTION:
            raise CapError(f"perception {self.perception!r} is not one of {', '.join(PERCEPTION)}")
        if self.max_turns < 1:
            raise CapError(f"turns must be at least 1, got {self.max_turns}")


def program_of(answer: str) -> str:
    """The program in a model's answer: its first ```python block, else the whole text."""
    match = _FENCE.search(answer or "")
    return (match.group(1) if match else answer or "").strip("\n")


class CapPolicy(Policy):
    name = "cap"

    def __init__(self, backend, embodiment: EmbodimentSpec, options: CapOptions = CapOptions(),
                 objects: tuple[str, ...] | None = None, call_log=None,
                 camera: CameraModel | None = None):
        """`camera`: the reference view's model, which visual perception needs."""
        options.check()
        self.backend, self.spec, self.options = backend, embodiment, options
        # The bodies locate() answers for ('block::block'): the task's; None: every body.
        self.objects = objects
        self.locator = None
        # Privileged: locate() reads body poses; nothing else of ground truth is used.
        self.privileged = options.perception == "privileged"
        if not self.privileged:
            if camera is None:
                raise CapError("perception=visual needs the reference camera's model")
            self.locator = VisualLocator(backend, camera, options.max_tokens, options.effort)
            self.depth_views = (camera.name,)
        self.call_log = call_log or (lambda record: None)
        self._run: ProgramRun | None = None
        self.reset("", 0)

    def attach_logs(self, call_log, event_log) -> None:
        self.call_log = call_log

    def reset(self, task: str, seed: int) -> None:
        if getattr(self, "_run", None) is not None:
            self._run.close()
        self._run = None
        self._turn = 0
        self._program = ""
        self._ended: End | None = None       # how the last program ended
        self._call: Call | None = None       # the motion primitive being played
        self._call_index = 0
        self._units: list[tuple[Action, float]] = []
        self._unit_count = 0
        self._awaiting = False               # a unit was sent; its result comes next decision
        self._located: list[dict] = []       # locate() answers since the last row
        self.model_calls = 0
        self.usage = UsageMeter()
        self.infrastructure_failure: BackendError | None = None

    def stats(self) -> dict:
        return {"model_calls": self.model_calls, "programs": self._turn,
                "usage": self.usage.summary()}

    # -- the decision ------------------------------------------------------------------
    def decide(self, obs: Observation) -> Decision:
        if self._awaiting:
            self._awaiting = False
            self._settle(obs)
        if self._units:
            return self._emit()
        if self._run is None:
            if self._turn >= self.options.max_turns:
                return Decision((single(Unit.DONE),), "fine",
                                f"{self._turn} programs without done(): the turn cap",
                                info={"cap": {"turn": self._turn, "end": "turn_cap"}})
            rejected = self._new_program(obs)
            if rejected is not None:
                return rejected
        while True:
            message = self._run.next()
            if isinstance(message, End):
                return self._program_ended(message)
            self._call_index += 1
            problem = self._arguments_problem(message)
            if problem:
                self._run.answer(error=problem)
            elif message.name == "locate":
                self._locate(obs, message)
            elif message.name == "done":
                self._run.close()
                self._run = None
                return Decision((single(Unit.DONE),), "fine", "the program called done()",
                                info={"cap": self._row_info(message, 1, 1)})
            else:
                try:
                    self._units = self._units_for(obs, message)
                except _Refused as e:
                    self._run.answer(error=str(e))
                    continue
                self._call, self._unit_count = message, len(self._units)
                if self._units:
                    return self._emit()
                self._run.answer(value=self._position(obs))   # nothing to move

    # -- a program -----------------------------------------------------------------------
    def _new_program(self, obs: Observation) -> Decision | None:
        """Ask for the next program and start it; a refused one ends the turn (its row)."""
        self._turn += 1
        self._call_index = 0
        images = {k: v for k, v in obs.images.items() if not k.endswith(BEFORE_SUFFIX)}
        request = ModelRequest(role="cap", prompt=self._prompt(obs), images=tuple(images.items()),
                               effort=self.options.effort, max_tokens=self.options.max_tokens,
                               response="text")
        try:
            result, record = call_model(self.backend, request, obs.step)
        except BackendError as e:
            self.infrastructure_failure = e
            raise
        self._answered(result)
        self._program = program_of(result.text)
        record.update(turn=self._turn, program=self._program)
        try:
            check_program(self._program, API, self.options.limits)
        except ProgramRejected as e:
            record.update(check="rejected", problem=str(e))
            self.call_log(record)
            return self._program_ended(End("rejected", e.reason, e.line))
        record.update(check="ok")
        self.call_log(record)
        self._run = ProgramRun(self._program, API, self.options.limits)
        return None

    def _answered(self, result) -> None:
        self.model_calls += 1
        self.usage.record(result)

    def _program_ended(self, end: End) -> Decision:
        """The row that ends a turn without done(): hold still, say how it ended."""
        if self._run is not None:
            self._run.close()
        self._run, self._ended = None, end
        info = {"turn": self._turn, "end": end.how, "message": end.message, "line": end.line}
        if self._located:       # the answers this program got, a failed one's reason too
            info["located"], self._located = self._located, []
        return Decision((single(Unit.STILL),), "fine",
                        f"program {self._turn} ended: {end.text}", info={"cap": info})

    def _prompt(self, obs: Observation) -> str:
        lo, hi = self.spec.workspace_bounds()
        bodies = self._poses(obs) if self.privileged else (self.objects or ())
        objects = sorted({key.split("::")[0] for key in bodies})
        locate = prompt_sections("cap_locate")[self.options.perception]
        previous = ""
        if self._ended is not None:
            previous = (f"YOUR LAST PROGRAM (program {self._turn - 1}):\n```python\n"
                        f"{self._program}\n```\nIt ended: {self._ended.text}. The views show "
                        "the scene now; write the next program.")
        return render(prompt_text("cap"), {
            "task": obs.task, "objects": ", ".join(objects) or "none",
            "tool": _point_text(obs.proprio.ee_pose.translation()),
            "gripper": "closed" if obs.proprio.gripper_closed else "open",
            "rotation_step": f"{self.spec.rotation_step_deg:g}",
            "floor": f"{self.spec.table_floor:.3f}",
            "x_range": f"{lo[0]:.2f}..{hi[0]:.2f}", "y_range": f"{lo[1]:.2f}..{hi[1]:.2f}",
            "z_range": f"{lo[2]:.2f}..{hi[2]:.2f}", "previous": previous,
            "locate": render(locate, {"view": self.locator.camera.name if self.locator else ""})})

    # -- primitives ----------------------------------------------------------------------
    def _arguments_problem(self, call: Call) -> str:
        want = _ARITY.get(call.name)
        if want is None:
            return f"{call.name} is not a primitive"
        if len(call.args) != want:
            return f"{call.name}() takes {want} argument{'s' * (want != 1)}, got {len(call.args)}"
        if call.name in ("locate", "rotate"):
            first = call.args[0]
            if not isinstance(first, str):
                return f"{call.name}()'s first argument is a name, got {first!r}"
            numbers = call.args[1:]
        else:
            numbers = call.args
        for value in numbers:
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                return f"{call.name}() takes finite numbers, got {value!r}"
        return ""

    def _locate(self, obs: Observation, call: Call) -> None:
        if self.locator is not None:
            self._locate_visual(obs, call)
            return
        poses = self._poses(obs)
        want = call.args[0].strip().lower().replace(" ", "_")
        found = sorted({key for key in poses
                        if want in (key.lower(), *key.lower().split("::"))})
        if len(found) != 1:
            names = ", ".join(sorted({key.split("::")[0] for key in poses}))
            why = "names several bodies" if found else "is no object here"
            self._run.answer(error=f"locate({call.args[0]!r}): that {why}; objects: {names}")
            return
        point = [float(v) for v in poses[found[0]].translation()]
        self._located.append({"name": call.args[0], "point": [round(v, 4) for v in point]})
        self._run.answer(value=point)

    def _locate_visual(self, obs: Observation, call: Call) -> None:
        name = call.args[0]
        try:
            point, seen = self.locator.locate(obs, name, self._answered, self.call_log)
        except BackendError as e:
            self.infrastructure_failure = e
            raise
        except LocateError as e:
            self._located.append({"name": name, "problem": str(e)})
            self._run.answer(error=f"locate({name!r}): {e}")
            return
        self._located.append({"name": name, "point": [round(v, 4) for v in point], **seen})
        self._run.answer(value=point)

    def _units_for(self, obs: Observation, call: Call) -> list[tuple[Action, float]]:
        if call.name in ("grasp", "release"):
            return [(single(Unit.GRASP if call.name == "grasp" else Unit.RELEASE), 0.0)]
        if call.name == "rotate":
            axis, degrees = call.args
            if axis not in self.spec.rotation_axes:
                raise _Refused(f"rotate: axis {axis!r} is not one of "
                               f"{', '.join(self.spec.rotation_axes)}")
            unit = Unit.ROTATE_CCW if degrees > 0 else Unit.ROTATE_CW
            # The interpreter turns by the embodiment's rotation step per unit.
            count = round(abs(degrees) / self.spec.rotation_step_deg)
            return [(single(unit, axis), 0.0)] * count
        here = obs.proprio.ee_setpoint.translation()
        target = np.asarray(call.args, float) + (here if call.name == "move_by" else 0.0)
        semantic = np.linalg.solve(self.spec.R_E, target - here)
        # Rise first, descend last: the hand travels above what stands on the table.
        order = (2, 0, 1) if semantic[2] > 0 else (0, 1, 2)
        units = []
        for axis in order:
            length = abs(float(semantic[axis]))
            if length < MIN_MOVE:
                continue
            count = math.ceil(length / self.spec.max_translation_per_step - 1e-9)
            direction = [0, 0, 0]
            direction[axis] = 1 if semantic[axis] > 0 else -1
            units += [(_move_unit(direction), length / count)] * count
        return units

    def _emit(self) -> Decision:
        action, step = self._units.pop(0)
        self._awaiting = True
        index = self._unit_count - len(self._units)
        return Decision((action,), step or "fine", f"{self._call.name}{self._call.args}",
                        info={"cap": self._row_info(self._call, index, self._unit_count)})

    def _settle(self, obs: Observation) -> None:
        """The last unit's result: a refused one raises in the program, the call's
        last one returns its measurement."""
        result = obs.history[-1].result if obs.history else None
        if result is not None and (result.blocked or result.not_reached):
            self._units = []
            self._run.answer(error=f"{self._call.name}{self._call.args} {result.status}: "
                                   f"{result.reason or 'the arm did not follow'}")
        elif not self._units:
            value = (float(obs.proprio.gripper_width) if self._call.name in ("grasp", "release")
                     else self._position(obs))
            self._run.answer(value=value)

    def _row_info(self, call: Call, unit: int, units: int) -> dict:
        info = {"turn": self._turn, "call": {"name": call.name, "args": list(call.args)},
                "index": self._call_index, "unit": unit, "units": units}
        if self._located:
            info["located"], self._located = self._located, []
        return info

    def _poses(self, obs: Observation) -> dict:
        poses = obs.privileged or {}
        return poses if self.objects is None else {k: poses[k] for k in self.objects if k in poses}

    @staticmethod
    def _position(obs: Observation) -> list[float]:
        return [float(v) for v in obs.proprio.ee_pose.translation()]


def _move_unit(direction) -> Action:
    unit = next(u for u, d in MOVE_DIRECTIONS.items() if d == tuple(direction))
    return Action((unit,))


def _point_text(point) -> str:
    return "(" + ", ".join(f"{float(v):.3f}" for v in point) + ")"
