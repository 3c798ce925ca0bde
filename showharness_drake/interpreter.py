"""The SemanticInterpreter g_E: semantic units in, bounded Cartesian setpoints out.

Implements eq. 4 of the paper,

    s_{t+1} = Pi_E( x_t + sigma_t R_E d_a,  exp(theta_t [R_E r_a]x) Q_t ),

with the setpoint s_t = (x_t, Q_t) held in the Context. `ground()` is the pure
function; `SemanticInterpreter` is the Drake system that applies it each time
the DecisionSystem issues a new command. Gripper units bypass the pose update.
Pi_E here is: clip a translation longer than the per-step limit, clip a
rotation larger than the per-step limit, and *block* (leave the setpoint
unchanged) any unit that would take the setpoint out of the workspace box,
below the table floor, or tilt the hand past max_tilt_deg, and a composite
diagonal when the embodiment has them off. A setpoint outside the box (an
arm that started there) admits only moves that bring it back: nearer the box,
further out on no axis. Every unit yields a
StepResult saying what was commanded, what was applied, and why they differ.

A continuous target (targets.py, a learned low-level policy's answer) takes
the same limits in `project_target`: its position is clipped into the box
(above the floor) and to the per-step translation, its turn to the per-step
rotation, an orientation past max_tilt_deg is held, its width to the
gripper's range; a pose the arm cannot reach is blocked, as a unit is.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Protocol

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from showharness_drake.actions import Action, Unit
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.targets import Target, is_target

STATUS_OK = "ok"
STATUS_CLIPPED = "clipped"
STATUS_BLOCKED = "blocked"
STATUS_GRIPPER = "gripper"
STATUS_NO_MOTION = "no_motion"  # DONE and STILL
# Set when the step closes, not here: an ok or clipped unit the measured tool
# did not follow (agent/execution.py).
STATUS_NOT_REACHED = "not_reached"


@dataclasses.dataclass(frozen=True)
class ActionCommand:
    """What the DecisionSystem sends: the `seq`-th unit and its step size (m),
    or a continuous Target (its step unused)."""

    seq: int = 0
    action: Action | Target | None = None
    step: float = 0.0


@dataclasses.dataclass(frozen=True)
class StepResult:
    seq: int
    token: str
    kind: str
    step: float
    commanded_translation: tuple[float, float, float]
    applied_translation: tuple[float, float, float]
    commanded_rotation_deg: float
    applied_rotation_deg: float
    status: str
    reason: str = ""
    # The measured tool move, filled when the step of a moving unit closes.
    measured_translation: tuple[float, float, float] | None = None
    measured_rotation_deg: float | None = None
    # A continuous target's finger opening (m), as answered and as applied.
    commanded_gripper_width: float | None = None
    applied_gripper_width: float | None = None

    @property
    def blocked(self) -> bool:
        return self.status == STATUS_BLOCKED

    @property
    def clipped(self) -> bool:
        return self.status == STATUS_CLIPPED

    @property
    def not_reached(self) -> bool:
        return self.status == STATUS_NOT_REACHED

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def ground(spec: EmbodimentSpec, setpoint: RigidTransform, action: Action, step: float,
           reference_axis: np.ndarray, seq: int = 0,
           unreachable: Callable[[RigidTransform], str] | None = None
           ) -> tuple[RigidTransform, StepResult]:
    """Apply one unit to `setpoint`; returns the new setpoint and what happened.

    `reference_axis` is the hand's approach axis (motion frame) when the
    episode started; max_tilt_deg is measured from it. `unreachable(X)`, where
    the embodiment has one, says why the arm cannot take the pose X ("" when it
    can): such a unit is blocked rather than left to the controller to clip.
    """
    new, result = _ground(spec, setpoint, action, step, reference_axis, seq)
    if unreachable is not None and result.status in (STATUS_OK, STATUS_CLIPPED):
        reason = unreachable(new)
        if reason:
            return setpoint, dataclasses.replace(
                result, applied_translation=(0.0, 0.0, 0.0), applied_rotation_deg=0.0,
                status=STATUS_BLOCKED, reason=f"the arm cannot reach it: {reason}")
    return new, result


def _ground(spec: EmbodimentSpec, setpoint: RigidTransform, action: Action, step: float,
            reference_axis: np.ndarray, seq: int) -> tuple[RigidTransform, StepResult]:
    base = dict(seq=seq, token=action.token, kind=action.kind, step=float(step))
    zero = (0.0, 0.0, 0.0)
    if action.is_gripper:
        return setpoint, StepResult(**base, commanded_translation=zero, applied_translation=zero,
                                    commanded_rotation_deg=0.0, applied_rotation_deg=0.0,
                                    status=STATUS_GRIPPER)
    if not (action.is_move or action.is_rotation):
        return setpoint, StepResult(**base, commanded_translation=zero, applied_translation=zero,
                                    commanded_rotation_deg=0.0, applied_rotation_deg=0.0,
                                    status=STATUS_NO_MOTION)
    # Second line of defence behind input validation: a NaN compares false
    # with every limit below, so it would pass them all into the setpoint.
    if not (math.isfinite(step) and step > 0):
        return setpoint, StepResult(
            **base, commanded_translation=zero, applied_translation=zero,
            commanded_rotation_deg=0.0, applied_rotation_deg=0.0, status=STATUS_BLOCKED,
            reason=f"step {step} is not a finite positive number")
    R_E = spec.R_E
    x = setpoint.translation()
    Q = setpoint.rotation()
    status, reasons = STATUS_OK, []
    lo, hi = spec.workspace_bounds()
    outside = _outside(x, lo, hi)
    if outside.any() and not action.is_move:
        return setpoint, StepResult(
            **base, commanded_translation=zero, applied_translation=zero,
            commanded_rotation_deg=0.0, applied_rotation_deg=0.0, status=STATUS_BLOCKED,
            reason=_outside_reason(spec, x, outside))

    if action.is_move:
        dx_cmd = step * (R_E @ action.translation_direction())
        if action.is_composite and not spec.composite_moves:
            return setpoint, StepResult(
                **base, commanded_translation=tuple(map(float, dx_cmd)), applied_translation=zero,
                commanded_rotation_deg=0.0, applied_rotation_deg=0.0, status=STATUS_BLOCKED,
                reason="composite moves are off for this embodiment (embodiment.composite_moves)")
        dx = dx_cmd
        norm = float(np.linalg.norm(dx))
        if norm > spec.max_translation_per_step + 1e-12:
            dx = dx * (spec.max_translation_per_step / norm)
            status = STATUS_CLIPPED
            reasons.append(f"translation {norm:.3f} m clipped to the per-step limit "
                           f"{spec.max_translation_per_step:.3f} m")
        x_new = x + dx
        violations = [] if np.all(np.isfinite(x_new)) else [f"setpoint {x_new.tolist()} is not finite"]
        # Further out on no axis (from inside: not out at all).
        for i, axis in enumerate("xyz"):
            if x_new[i] < lo[i] - 1e-9 and dx[i] < 0:
                what = "table floor" if i == 2 and lo[2] == spec.table_floor else f"workspace {axis} min"
                violations.append(f"{axis} {x_new[i]:.3f} m below the {what} {lo[i]:.3f} m")
            if x_new[i] > hi[i] + 1e-9 and dx[i] > 0:
                violations.append(f"{axis} {x_new[i]:.3f} m above the workspace {axis} max {hi[i]:.3f} m")
        if outside.any() and (violations or not _outside(x_new, lo, hi).sum() < outside.sum() - 1e-9):
            violations.append(_outside_reason(spec, x, outside))
        if violations:
            return setpoint, StepResult(
                **base, commanded_translation=tuple(map(float, dx_cmd)), applied_translation=zero,
                commanded_rotation_deg=0.0, applied_rotation_deg=0.0, status=STATUS_BLOCKED,
                reason="would leave the safe workspace: " + "; ".join(violations))
        new = RigidTransform(Q, x_new)
        return new, StepResult(**base, commanded_translation=tuple(map(float, dx_cmd)),
                               applied_translation=tuple(map(float, dx)),
                               commanded_rotation_deg=0.0, applied_rotation_deg=0.0,
                               status=status, reason="; ".join(reasons))

    # Rotation: the step is an angle in degrees (the embodiment's rotation_step_deg).
    theta_cmd = float(step)
    theta = min(theta_cmd, spec.max_rotation_per_step_deg)
    if theta < theta_cmd:
        status = STATUS_CLIPPED
        reasons.append(f"rotation {theta_cmd:.1f} deg clipped to the per-step limit "
                       f"{spec.max_rotation_per_step_deg:.1f} deg")
    axis = R_E @ action.rotation_vector()
    Q_new = RotationMatrix(AngleAxis(np.radians(theta), axis / np.linalg.norm(axis))) @ Q
    approach = Q_new.matrix()[:, 2]
    tilt = np.degrees(np.arccos(np.clip(approach @ reference_axis, -1.0, 1.0)))
    signed = theta_cmd if action.unit is Unit.ROTATE_CCW else -theta_cmd
    if not tilt <= spec.max_tilt_deg + 1e-9:  # NaN blocks too
        return setpoint, StepResult(
            **base, commanded_translation=zero, applied_translation=zero,
            commanded_rotation_deg=signed, applied_rotation_deg=0.0, status=STATUS_BLOCKED,
            reason=f"would tilt the hand {tilt:.1f} deg, past the limit {spec.max_tilt_deg:.1f} deg")
    applied = theta if action.unit is Unit.ROTATE_CCW else -theta
    return RigidTransform(Q_new, x), StepResult(
        **base, commanded_translation=zero, applied_translation=zero,
        commanded_rotation_deg=signed, applied_rotation_deg=applied,
        status=status, reason="; ".join(reasons))


def project_target(spec: EmbodimentSpec, setpoint: RigidTransform, target: Target,
                   reference_axis: np.ndarray, width: float, seq: int = 0,
                   unreachable: Callable[[RigidTransform], str] | None = None
                   ) -> tuple[RigidTransform, StepResult, float]:
    """Apply one continuous target to `setpoint` (and the gripper `width`):
    the new setpoint, what happened, and the new width."""
    base = dict(seq=seq, token=target.token, kind=target.kind, step=0.0,
                commanded_gripper_width=float(target.gripper_width))
    zero = (0.0, 0.0, 0.0)
    if not np.all(np.isfinite([*target.position, *target.rpy, target.gripper_width])):
        return setpoint, StepResult(
            **base, commanded_translation=zero, applied_translation=zero,
            commanded_rotation_deg=0.0, applied_rotation_deg=0.0, status=STATUS_BLOCKED,
            reason=f"the target {list(target.raw)} is not finite",
            applied_gripper_width=width), width
    x, Q = setpoint.translation(), setpoint.rotation()
    lo, hi = spec.workspace_bounds()
    goal = np.asarray(target.position, float)
    reasons = []
    for i, axis in enumerate("xyz"):
        if goal[i] < lo[i] - 1e-9:
            what = "table floor" if i == 2 and lo[2] == spec.table_floor else f"workspace {axis} min"
            reasons.append(f"{axis} {goal[i]:.3f} m clipped to the {what} {lo[i]:.3f} m")
        elif goal[i] > hi[i] + 1e-9:
            reasons.append(f"{axis} {goal[i]:.3f} m clipped to the workspace {axis} max {hi[i]:.3f} m")
    # Toward the box's nearest point: from outside it, nearer on every axis.
    dx = np.clip(goal, lo, hi) - x
    norm = float(np.linalg.norm(dx))
    if norm > spec.max_translation_per_step + 1e-12:
        dx = dx * (spec.max_translation_per_step / norm)
        reasons.append(f"translation {norm:.3f} m clipped to the per-step limit "
                       f"{spec.max_translation_per_step:.3f} m")
    turn = RotationMatrix(RollPitchYaw(target.rpy)) @ Q.inverse()
    angle_axis = turn.ToAngleAxis()
    commanded_deg = float(np.degrees(angle_axis.angle()))
    applied_deg = min(commanded_deg, spec.max_rotation_per_step_deg)
    if applied_deg < commanded_deg:
        reasons.append(f"rotation {commanded_deg:.1f} deg clipped to the per-step limit "
                       f"{spec.max_rotation_per_step_deg:.1f} deg")
    Q_new = RotationMatrix(AngleAxis(np.radians(applied_deg), angle_axis.axis())) @ Q
    tilt = np.degrees(np.arccos(np.clip(Q_new.matrix()[:, 2] @ reference_axis, -1.0, 1.0)))
    if not tilt <= spec.max_tilt_deg + 1e-9:
        Q_new, applied_deg = Q, 0.0
        reasons.append(f"orientation held: it would tilt the hand {tilt:.1f} deg, past the "
                       f"limit {spec.max_tilt_deg:.1f} deg")
    new_width = float(np.clip(target.gripper_width, spec.gripper_closed_width,
                              spec.gripper_open_width))
    if abs(new_width - target.gripper_width) > 1e-9:
        reasons.append(f"gripper width {target.gripper_width:.4f} m clipped to "
                       f"{new_width:.4f} m (the gripper's range)")
    commanded = tuple(float(v) for v in goal - x)
    new = RigidTransform(Q_new, x + dx)
    moved = float(np.linalg.norm(dx)) > 1e-6 or applied_deg > 1e-3
    asked = float(np.linalg.norm(goal - x)) > 1e-6 or commanded_deg > 1e-3
    status = STATUS_OK if not reasons else (STATUS_CLIPPED if moved or not asked else STATUS_BLOCKED)
    reason = unreachable(new) if unreachable is not None and moved else ""
    if reason:
        new, dx, applied_deg = setpoint, np.zeros(3), 0.0
        status, reasons = STATUS_BLOCKED, [f"the arm cannot reach it: {reason}"]
    return new, StepResult(
        **base, commanded_translation=commanded, applied_translation=tuple(map(float, dx)),
        commanded_rotation_deg=commanded_deg, applied_rotation_deg=float(applied_deg),
        status=status, reason="; ".join(reasons), applied_gripper_width=new_width), new_width


def _outside(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """How far `x` is outside the box on each axis (m, 0 inside; a setpoint
    on a face, to rounding, is inside)."""
    out = np.maximum(lo - x, x - hi)
    return np.where(out > 1e-9, out, 0.0)


def _outside_reason(spec: EmbodimentSpec, x: np.ndarray, outside: np.ndarray) -> str:
    lo, hi = spec.workspace_bounds()
    where = []
    for i, axis in enumerate("xyz"):
        if outside[i] > 0:
            below = x[i] < lo[i]
            what = ("table floor" if below and i == 2 and lo[2] == spec.table_floor
                    else f"workspace {axis} " + ("min" if below else "max"))
            side, bound = ("below", lo[i]) if below else ("above", hi[i])
            where.append(f"{axis} {x[i]:.3f} m is {1000 * outside[i]:.1f} mm {side} the {what} "
                         f"{bound:.3f} m")
    return ("the hand is outside the safe workspace (" + "; ".join(where)
            + "): only moves that bring it back toward the box are admitted")


class ReachCheck(Protocol):
    """Whether the arm can take a tool pose: "" when it can, else why not.
    `q` is the arm's measured joint positions (a seed for the IK)."""

    def __call__(self, X_target: RigidTransform, q: np.ndarray) -> str: ...


@dataclasses.dataclass(frozen=True)
class _InterpreterState:
    setpoint: RigidTransform
    reference_axis: np.ndarray
    gripper_width: float
    last_seq: int
    last_result: StepResult | None

    def __deepcopy__(self, memo):
        # Immutable: Drake clones abstract state at every unrestricted
        # update, and sharing is safe where nothing is ever mutated.
        return self


class SemanticInterpreter(LeafSystem):
    """Drake system for one arm.

    Input ``action`` (ActionCommand) and ``<arm>.ee_pose_measured`` (used once,
    at initialization, to start the setpoint where the hand is). Outputs
    ``<arm>.ee_pose_command`` (RigidTransform), ``<arm>.gripper_command``
    (desired width, m) and ``<arm>.step_result`` (the last StepResult, or None).
    A new command is applied at the first update after its `seq` changes.
    With a `reach_check` (an arm whose kinematics cannot follow every pose
    inside the workspace box, e.g. a 6-joint arm near its wrist limits) it also
    reads ``<arm>.joint_state_measured`` and blocks a unit the arm cannot reach.
    """

    def __init__(self, spec: EmbodimentSpec, arm: str, update_period: float = 0.02,
                 update_offset: float = 0.0, reach_check: ReachCheck | None = None,
                 num_joints: int = 0):
        super().__init__()
        self._spec = spec
        self.arm = arm
        self._reach = reach_check
        self._joints_port = None
        if reach_check is not None:
            self._joints_port = self.DeclareVectorInputPort(
                f"{arm}.joint_state_measured", 2 * num_joints)
            self._num_joints = num_joints
        self._action_port = self.DeclareAbstractInputPort(
            "action", AbstractValue.Make(ActionCommand()))
        self._measured_port = self.DeclareAbstractInputPort(
            f"{arm}.ee_pose_measured", AbstractValue.Make(RigidTransform()))
        initial = _InterpreterState(RigidTransform(), np.array([0.0, 0.0, -1.0]),
                                    spec.gripper_open_width, 0, None)
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(initial))
        ticket = {self.abstract_state_ticket(self._state_index)}
        self.DeclareAbstractOutputPort(
            f"{arm}.ee_pose_command", lambda: AbstractValue.Make(RigidTransform()),
            self._calc_pose_command, prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort(
            f"{arm}.gripper_command", BasicVector(1), self._calc_gripper_command,
            prerequisites_of_calc=ticket)
        self.DeclareAbstractOutputPort(
            f"{arm}.step_result", lambda: AbstractValue.Make(None),
            self._calc_step_result, prerequisites_of_calc=ticket)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(update_period, update_offset, self._update)

    def _get(self, context) -> _InterpreterState:
        return context.get_abstract_state(self._state_index).get_value()

    def setpoint(self, context) -> RigidTransform:
        return self._get(context).setpoint

    def _initialize(self, context, state):
        X = self._measured_port.Eval(context)
        axis = X.rotation().matrix()[:, 2].copy()
        state.get_mutable_abstract_state(self._state_index).set_value(
            _InterpreterState(X, axis, self._spec.gripper_open_width, 0, None))
        return EventStatus.Succeeded()

    def _update(self, context, state):
        current = self._get(context)
        command = self._action_port.Eval(context)
        if command.action is None or command.seq == current.last_seq:
            return EventStatus.DidNothing()
        unreachable = None
        if self._reach is not None:
            q = np.array(self._joints_port.Eval(context)[:self._num_joints])
            unreachable = lambda X: self._reach(X, q)
        width = current.gripper_width
        if is_target(command.action):
            setpoint, result, width = project_target(
                self._spec, current.setpoint, command.action, current.reference_axis, width,
                seq=command.seq, unreachable=unreachable)
        else:
            setpoint, result = ground(self._spec, current.setpoint, command.action, command.step,
                                      current.reference_axis, seq=command.seq,
                                      unreachable=unreachable)
        if command.action.unit is Unit.GRASP:
            width = self._spec.gripper_closed_width
        elif command.action.unit is Unit.RELEASE:
            width = self._spec.gripper_open_width
        state.get_mutable_abstract_state(self._state_index).set_value(
            _InterpreterState(setpoint, current.reference_axis, width, command.seq, result))
        return EventStatus.Succeeded()

    def _calc_pose_command(self, context, output):
        output.set_value(self._get(context).setpoint)

    def _calc_gripper_command(self, context, output):
        output.SetAtIndex(0, self._get(context).gripper_width)

    def _calc_step_result(self, context, output):
        output.set_value(self._get(context).last_result)
