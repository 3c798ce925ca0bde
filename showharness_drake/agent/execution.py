"""What the arm did with a motion unit, measured when its step closes.

The interpreter's StepResult says what was commanded and applied to the
setpoint; this says whether the tool followed. A unit is `ok` (or
`clipped`) only when the measured move matches the applied one: the tool
ended within the settle tolerance of the unit's setpoint, and its measured
displacement and turn differ from the applied ones by no more than twice
that tolerance (the tolerance at each end: where the unit started and where
it ended). Otherwise it is STATUS_NOT_REACHED, with the measured move in the
result and the reason: an arm that stalled (a controller or driver that
refused the pose, an obstacle, a budget too short), or one that started off
the previous setpoint (an earlier unit it had not reached) and so made
another move than this one's, though it ends at its setpoint.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from showharness_drake.actions import Action, Unit
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.interpreter import (
    STATUS_CLIPPED, STATUS_NOT_REACHED, STATUS_OK, StepResult)
from showharness_drake.scenario import DecisionConfig
from showharness_drake.targets import is_target


def judge_motion(spec: EmbodimentSpec, action: Action, result: StepResult | None,
                 before: RigidTransform, after: RigidTransform, setpoint: RigidTransform,
                 cfg: DecisionConfig, elapsed: float) -> StepResult | None:
    """`result` with the measured move filled in, and STATUS_NOT_REACHED when
    the tool did not make it; `before` and `after`: the measured tool pose
    when the unit was issued and when its step closed, `setpoint` the
    interpreter's after the unit. Other units' results pass unchanged. A
    continuous target gets its measured move only: its step ends with its
    control period, before the tool can settle."""
    if result is None or result.status not in (STATUS_OK, STATUS_CLIPPED):
        return result
    moved = after.translation() - before.translation()
    R_moved = after.rotation() @ before.rotation().inverse()
    if is_target(action):
        return dataclasses.replace(result, measured_translation=tuple(float(v) for v in moved),
                                   measured_rotation_deg=_degrees(R_moved))
    R_applied = _applied_rotation(spec, action, result)
    turned = _signed_turn(R_moved, spec, action)
    measured = dict(measured_translation=tuple(float(v) for v in moved),
                    measured_rotation_deg=turned)
    off_move = float(np.linalg.norm(moved - np.asarray(result.applied_translation)))
    off_turn = _degrees(R_applied.inverse() @ R_moved)
    off_end = float(np.linalg.norm(setpoint.translation() - after.translation()))
    off_end_turn = _degrees(setpoint.rotation().inverse() @ after.rotation())
    if (off_end <= cfg.position_tolerance and off_end_turn <= cfg.rotation_tolerance_deg
            and off_move <= 2 * cfg.position_tolerance
            and off_turn <= 2 * cfg.rotation_tolerance_deg):
        return dataclasses.replace(result, **measured)
    applied = np.asarray(result.applied_translation)
    what = (f"the tool moved {_cm(moved)} cm, turned {turned:.1f} deg, for the {_cm(applied)} cm, "
            f"{result.applied_rotation_deg:.1f} deg applied")
    if off_end > cfg.position_tolerance or off_end_turn > cfg.rotation_tolerance_deg:
        why = (f"it ended {1000 * off_end:.1f} mm and {off_end_turn:.1f} deg from its setpoint "
               f"after {elapsed:.2f} s (tolerance {1000 * cfg.position_tolerance:g} mm, "
               f"{cfg.rotation_tolerance_deg:g} deg; budget {cfg.move_time_budget:g} s)")
    else:
        start_off = float(np.linalg.norm(moved - applied))
        why = (f"it is at its setpoint, but started about {1000 * start_off:.1f} mm off the "
               f"previous one (an earlier unit not reached), so it did not make this move")
    reason = f"not reached: {what}; {why}"
    if result.reason:
        reason += f" ({result.reason})"
    return dataclasses.replace(result, status=STATUS_NOT_REACHED, reason=reason, **measured)


def history_label(entry) -> str:
    """A HistoryEntry as the model's recent moves show it: the token, marked
    `(not reached)` when the arm did not make it."""
    result = entry.result
    return entry.action.token + ("(not reached)" if result is not None and result.not_reached else "")


def pose_from_vector(v) -> RigidTransform:
    """A row's [x y z roll pitch yaw] pose (decision.pose_vector) as a transform."""
    return RigidTransform(RollPitchYaw(v[3:6]), v[:3])


def _applied_rotation(spec: EmbodimentSpec, action: Action, result: StepResult) -> RotationMatrix:
    """The turn the interpreter applied to the setpoint (identity for a move):
    the same axis, R_E r_a, as interpreter.ground."""
    if not action.is_rotation or result.applied_rotation_deg == 0.0:
        return RotationMatrix()
    axis = spec.R_E @ action.rotation_vector()
    return RotationMatrix(AngleAxis(np.radians(abs(result.applied_rotation_deg)),
                                    axis / np.linalg.norm(axis)))


def _signed_turn(R_moved: RotationMatrix, spec: EmbodimentSpec, action: Action) -> float:
    """The measured turn (deg): for a rotation unit about its axis, signed as
    the result's applied_rotation_deg; for a move, how far the tool turned."""
    angle_axis = R_moved.ToAngleAxis()
    angle = float(np.degrees(angle_axis.angle()))
    if not action.is_rotation:
        return angle
    axis = spec.R_E @ action.rotation_vector()
    along = angle * float(angle_axis.axis() @ (axis / np.linalg.norm(axis)))
    # The axis carries CW's sign; the result's angles are positive for CCW (interpreter.ground).
    return along if action.unit is Unit.ROTATE_CCW else -along


def _degrees(R: RotationMatrix) -> float:
    return float(np.degrees(R.ToAngleAxis().angle()))


def _cm(v) -> str:
    return "(" + ", ".join(f"{100 * x:.1f}" for x in v) + ")"
