"""Limits a hardware driver enforces on its own (station/hardware/config.py's
DriverLimits): the interpreter's workspace box and step sizes already bound
what a policy can ask; these hold even when something upstream is wrong.
Pure functions, shared by every driver, so each robot is held to the same rules."""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.common.eigen_geometry import AngleAxis

from showharness_drake.station.hardware.config import DriverLimits
from showharness_drake.station.hardware.drivers import SetpointRefused


def _rotation_between_deg(R_a: RotationMatrix, R_b: RotationMatrix) -> float:
    return float(np.degrees(AngleAxis((R_a.inverse() @ R_b).matrix()).angle()))


def check_setpoint(device: str, X_measured: RigidTransform, X_new: RigidTransform,
                   limits: DriverLimits) -> None:
    """SetpointRefused unless `X_new` is within the jump limits of where the tool is."""
    reason = setpoint_jump_reason(X_measured, X_new, limits)
    if reason:
        raise SetpointRefused(device, reason)


def setpoint_jump_reason(X_measured: RigidTransform, X_new: RigidTransform, limits: DriverLimits,
                         slack: float = 0.0, slack_deg: float = 0.0) -> str:
    """"" when `X_new` is within the jump limits of `X_measured`, each less its
    slack (the interpreter's check keeps some in hand), else why not."""
    jump = float(np.linalg.norm(X_new.translation() - X_measured.translation()))
    if not jump <= limits.max_setpoint_jump - slack:    # NaN refused too
        return (f"setpoint {jump * 100:.1f} cm from the measured tool position; the limit is "
                f"{limits.max_setpoint_jump * 100:.1f} cm (limits.max_setpoint_jump)"
                + (f", less {slack * 1000:g} mm" if slack else ""))
    turn = _rotation_between_deg(X_measured.rotation(), X_new.rotation())
    if not turn <= limits.max_setpoint_rotation_jump_deg - slack_deg:
        return (f"setpoint turned {turn:.1f} deg from the measured tool orientation; the limit "
                f"is {limits.max_setpoint_rotation_jump_deg:.1f} deg "
                f"(limits.max_setpoint_rotation_jump_deg)"
                + (f", less {slack_deg:g} deg" if slack_deg else ""))
    return ""


def check_joint_targets(device: str, q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                        limits: DriverLimits, names=None) -> None:
    """SetpointRefused when a joint target is non-finite or within the margin of its limit."""
    q, lower, upper = (np.asarray(a, float) for a in (q, lower, upper))
    margin = np.radians(limits.joint_limit_margin_deg)
    bad = ~np.isfinite(q) | (q < lower + margin) | (q > upper - margin)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        name = names[i] if names is not None else f"joint {i + 1}"
        raise SetpointRefused(device, f"{name} target {np.degrees(q[i]):.1f} deg is outside "
                                      f"[{np.degrees(lower[i]):.1f}, {np.degrees(upper[i]):.1f}] "
                                      f"deg less the {limits.joint_limit_margin_deg:g} deg margin")


def step_pose_toward(X_from: RigidTransform, X_goal: RigidTransform, dt: float,
                     limits: DriverLimits) -> RigidTransform:
    """The pose one period `dt` along the way from `X_from` to `X_goal`, with
    the tool's linear and angular speed capped (straight line, slerp)."""
    p_from, p_goal = X_from.translation(), X_goal.translation()
    distance = float(np.linalg.norm(p_goal - p_from))
    turn = np.radians(_rotation_between_deg(X_from.rotation(), X_goal.rotation()))
    fractions = [1.0]
    if distance > 0:
        fractions.append(limits.max_tool_speed * dt / distance)
    if turn > 0:
        fractions.append(np.radians(limits.max_tool_rotation_speed_deg) * dt / turn)
    s = min(fractions)
    if s >= 1.0:
        return X_goal
    q_from = X_from.rotation().ToQuaternion()
    q = q_from.slerp(s, X_goal.rotation().ToQuaternion())
    return RigidTransform(RotationMatrix(q), p_from + s * (p_goal - p_from))


def step_joints_toward(q_from: np.ndarray, q_goal: np.ndarray, dt: float,
                       limits: DriverLimits) -> np.ndarray:
    """Joint targets one period `dt` toward `q_goal`, every joint's speed capped
    (the largest move sets the pace, so the joints arrive together)."""
    q_from, q_goal = np.asarray(q_from, float), np.asarray(q_goal, float)
    delta = q_goal - q_from
    largest = float(np.max(np.abs(delta))) if delta.size else 0.0
    step = np.radians(limits.max_joint_speed_deg) * dt
    if largest <= step:
        return q_goal.copy()
    return q_from + delta * (step / largest)
