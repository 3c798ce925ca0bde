"""Unit response: one MV unit in each semantic direction and one ROTATE about
each of the embodiment's rotation axes, commanded from the home pose, in the
nonlinear closed loop (Drake's Simulator on the arm's continuous plant with
the station's whole controller stack, the diff-IK integrator included) and
in the linear model the stability check builds (Drake's linearization at
home, propagated with its matrix exponential from the old equilibrium toward
the new one, the tool's motion read through the exact forward kinematics of
the predicted joints). Each unit is held to the unit targets and the two responses to
each other.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from showharness_drake.analysis.closed_loop import (
    build_closed_loop, equilibrium_configuration, tool_pose)
from showharness_drake.analysis.criteria import Criteria
from showharness_drake.analysis.stability import linearize_at
from showharness_drake.scenario import ArmConfig, Scenario, controller_name
from showharness_drake.station.arm_models import make_control_plant
from showharness_drake.station.controllers.builders import controller_stack

SAMPLE_PERIOD = 0.005   # s between recorded samples
SEMANTIC = {"MV_FWD": (0, 1), "MV_BACK": (0, -1), "MV_LEFT": (1, 1), "MV_RIGHT": (1, -1),
            "MV_UP": (2, 1), "MV_DOWN": (2, -1)}
AXES = {"x": 0, "y": 1, "z": 2}


@dataclasses.dataclass
class UnitResponse:
    unit: str                    # e.g. "MV_FWD", "ROTATE_CCW(z)"
    kind: str                    # "translation" | "rotation"
    step: float                  # m or deg
    times: list[float]
    along: list[float]           # nonlinear: displacement along the unit (m or deg)
    along_linear: list[float]    # the linear model's prediction (empty: none)
    # ... driven by the IK stage's ramp of the joint targets (empty: no such stage)
    along_ramped: list[float] = dataclasses.field(default_factory=list)
    final: float = float("nan")              # along at the end
    off_axis: float = float("nan")           # max off-axis motion (m), either kind
    rotation_off_axis_deg: float = float("nan")  # max rotation about other axes
    overshoot: float = float("nan")          # fraction of the step
    settle_time: float = float("nan")        # s, inf: never within the decision tolerances
    linear_final: float = float("nan")
    linear_overshoot: float = float("nan")
    linear_settle_time: float = float("nan")
    # max |linear - nonlinear| along the unit, fraction of the step: against the
    # linearized loop simulated (the criterion), and against the whole stack
    # (differs where the linear model leaves the diff-IK integrator out).
    model_mismatch: float = float("nan")
    stack_mismatch: float = float("nan")
    failures: list[str] = dataclasses.field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.failures


@dataclasses.dataclass
class UnitResult:
    arm: str
    controller: str
    duration: float
    tolerances: dict             # the decision's settle tolerances used
    units: list[UnitResponse]
    seconds: float

    @property
    def passed(self) -> bool:
        return all(u.passed for u in self.units)

    def verdict(self) -> str:
        head = "PASS" if self.passed else "FAIL"
        worst_mismatch = max((u.model_mismatch for u in self.units
                              if np.isfinite(u.model_mismatch)), default=float("nan"))
        slowest = max(u.settle_time for u in self.units)
        worst_stack = max((u.stack_mismatch for u in self.units
                           if np.isfinite(u.stack_mismatch)), default=float("nan"))
        text = (f"{head} unit_response [{self.arm}, {self.controller}]: {len(self.units)} units "
                f"from home, slowest settles in {slowest:.2f} s, the linear model within "
                f"{100 * worst_mismatch:.1f}% of the step of its loop simulated")
        if abs(worst_stack - worst_mismatch) > 1e-9:
            text += f" ({100 * worst_stack:.1f}% of the whole controller stack)"
        failed = [u for u in self.units if not u.passed]
        if failed:
            text += f"; failing: {failed[0].unit}: {failed[0].failures[0]}"
            if len(failed) > 1:
                text += f" (+{len(failed) - 1} more units)"
        return text


def expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (numpy
    has none; the arguments here are A dt with small norm)."""
    squarings = max(0, int(np.ceil(np.log2(max(np.linalg.norm(M, 1), 1e-16)))) + 1)
    S = M / 2 ** squarings
    result, term = np.eye(len(M)), np.eye(len(M))
    for k in range(1, 16):
        term = term @ S / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def _units(arm: ArmConfig, X_home: RigidTransform):
    """(name, kind, step, 6-vector direction [w; v], target pose)."""
    embodiment = arm.embodiment
    R_E = np.asarray(embodiment.semantic_to_motion, float)
    for name, (axis, sign) in SEMANTIC.items():
        d = sign * R_E[:, axis]
        yield (name, "translation", embodiment.fine_step, np.concatenate([np.zeros(3), d]),
               RigidTransform(X_home.rotation(), X_home.translation() + embodiment.fine_step * d))
    theta = np.radians(embodiment.rotation_step_deg)
    for axis_name in embodiment.rotation_axes:
        for unit, sign in (("ROTATE_CCW", 1), ("ROTATE_CW", -1)):
            w = R_E[:, AXES[axis_name]]
            w = w / np.linalg.norm(w)
            R = RotationMatrix(AngleAxis(sign * theta, w)).multiply(X_home.rotation())
            yield (f"{unit}({axis_name})", "rotation", embodiment.rotation_step_deg,
                   np.concatenate([sign * w, np.zeros(3)]), RigidTransform(R, X_home.translation()))


def _displacement(X: RigidTransform, X_home: RigidTransform) -> np.ndarray:
    """[rotation vector of R R_home^T; p - p_home], world frame."""
    rel = X.rotation().multiply(X_home.rotation().inverse()).ToAngleAxis()
    return np.concatenate([rel.angle() * rel.axis(), X.translation() - X_home.translation()])


def check_units(scenario: Scenario, arm: ArmConfig, criteria: Criteria) -> UnitResult:
    start = time.perf_counter()
    control_plant = make_control_plant(scenario, arm)
    home = np.asarray(arm.home, float)
    X_home = tool_pose(control_plant, arm.tcp_frame, home)
    linear, _, _ = linearize_at(scenario, arm, home)
    context = control_plant.CreateDefaultContext()
    tool = control_plant.GetFrameByName(arm.tcp_frame)

    def tool_at(q) -> RigidTransform:
        control_plant.SetPositions(context, q)
        return tool.CalcPoseInWorld(context)
    duration = scenario.decision.move_time_budget
    times = np.arange(0.0, duration + 1e-9, SAMPLE_PERIOD)
    Phi = expm(linear.A() * SAMPLE_PERIOD)
    decision = scenario.decision
    # The impedance controller's linearized loop is the whole stack already.
    controller = controller_stack(arm.controller)
    pose_is_setpoint = controller.pose_setpoint
    units = []
    for name, kind, step, direction, X_target in _units(arm, X_home):
        stack = _simulate(build_closed_loop(scenario, arm, home, pose_command=X_target),
                          arm, home, times, X_home)
        q_new = equilibrium_configuration(control_plant, arm.tcp_frame, X_target, home)
        predicted = same_loop = ramped = None
        if q_new is not None:
            # The linear model from the old equilibrium toward the new one.
            n = len(home)
            x_eq = np.concatenate([q_new - home, np.zeros(n)])
            x = -x_eq.copy()
            # Linear joint dynamics, exact kinematics: the tool's displacement
            # is read through the forward kinematics of the predicted joints.
            # J dq, a first-order output map too, is off by 11 % of the step
            # for the Piper's 15 deg turn about forward, which moves the wrist
            # joints 33 deg near their singularity; that is kinematics, not
            # the loop's dynamics this check is about.
            predicted = []
            for _ in times:
                predicted.append(_displacement(
                    tool_at(home + x[:n] + x_eq[:n]), X_home))
                x = Phi @ x
            predicted = (np.array(predicted), _displacement(X_target, X_home))
            if (ramp_time := controller.ramp_time(arm.controller)) is not None:
                ramped = np.array([_displacement(tool_at(home + dq), X_home)
                                   for dq in _ramp_response(linear.A(), q_new - home, times,
                                                            ramp_time)])
            # The linearized loop itself, simulated: for a diff-IK arm the joint
            # targets jump to the new solution (the pass-through the linear
            # model assumes); for the impedance controller it is the stack.
            same_loop = stack if pose_is_setpoint else _simulate(
                build_closed_loop(scenario, arm, q_new), arm, home, times, X_home)
        units.append(_measure(name, kind, step, direction, times, stack, same_loop, predicted,
                              _displacement(X_target, X_home), decision, criteria, ramped))
    return UnitResult(arm.name, controller_name(arm.controller), duration,
                      {"position_tolerance": decision.position_tolerance,
                       "rotation_tolerance_deg": decision.rotation_tolerance_deg},
                      units, time.perf_counter() - start)


def _ramp_response(A: np.ndarray, dq: np.ndarray, times, move_time: float,
                   substeps: int = 10) -> list[np.ndarray]:
    """The linear loop's joint displacements when its joint targets follow the
    per-unit IK stage's ramp (IkJointTargets: smoothstep from home to home +
    dq over move_time, from t = 0) instead of jumping. The targets enter as
    x' = A (x - [u; 0]): with the gravity fed forward exactly the loop's only
    dependence on the target is the PD's Kp (u - q), so B = -A[:, :n]."""
    n = len(dq)
    h = (times[1] - times[0]) / substeps
    Phi = expm(A * h)
    x, out = np.zeros(2 * n), []
    for t in times:
        out.append(x[:n].copy())
        for k in range(substeps):
            s = min(max((t + (k + 0.5) * h) / move_time, 0.0), 1.0)
            w = np.concatenate([s * s * (3 - 2 * s) * dq, np.zeros(n)])
            x = w + Phi @ (x - w)
    return out


def _simulate(loop, arm, home, times, X_home) -> np.ndarray:
    """The tool's displacements from X_home at `times`, starting at rest at home."""
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    plant_context = loop.plant.GetMyContextFromRoot(context)
    loop.plant.SetPositions(plant_context, home)
    simulator.Initialize()
    tool = loop.plant.GetFrameByName(arm.tcp_frame)
    out = []
    for t in times:
        simulator.AdvanceTo(t)
        out.append(_displacement(tool.CalcPoseInWorld(plant_context), X_home))
    return np.array(out)


def _settle_time(times, error_ok: np.ndarray) -> float:
    if not error_ok[-1]:
        return float("inf")
    outside = np.flatnonzero(~error_ok)
    return float(times[outside[-1] + 1]) if len(outside) else 0.0


def _measure(name, kind, step, direction, times, nonlinear, same_loop, predicted, target,
             decision, criteria, ramped=None) -> UnitResponse:
    """`predicted`: (the linear model's displacements, their final value) or None;
    the linear model settles onto its own final value (first order in the step).
    `ramped`: the linear model driven by the IK stage's ramp, the prediction
    the whole stack is compared with where there is one."""
    scale = 1.0 if kind == "translation" else np.degrees(1.0)   # along in m or deg
    unit_step = step                                              # m or deg
    along = nonlinear @ direction * scale
    w, v = nonlinear[:, :3], nonlinear[:, 3:]
    if kind == "translation":
        off_axis = np.linalg.norm(v - np.outer(v @ direction[3:], direction[3:]), axis=1)
        rotation_off = np.degrees(np.linalg.norm(w, axis=1))
    else:
        off_axis = np.linalg.norm(v, axis=1)
        rotation_off = np.degrees(np.linalg.norm(w - np.outer(w @ direction[:3], direction[:3]),
                                                 axis=1))

    def settled(displacements, final):
        error = displacements - final
        return ((np.linalg.norm(error[:, 3:], axis=1) <= decision.position_tolerance)
                & (np.degrees(np.linalg.norm(error[:, :3], axis=1))
                   <= decision.rotation_tolerance_deg))

    response = UnitResponse(name, kind, step, times.tolist(), along.tolist(), [],
                            final=float(along[-1]), off_axis=float(off_axis.max()),
                            rotation_off_axis_deg=float(rotation_off.max()),
                            overshoot=float(max(0.0, along.max() - unit_step) / unit_step),
                            settle_time=_settle_time(times, settled(nonlinear, target)))
    if predicted is not None:
        predicted, linear_target = predicted
        linear_along = predicted @ direction * scale
        response.along_linear = linear_along.tolist()
        response.linear_final = float(linear_along[-1])
        response.linear_overshoot = float(max(0.0, linear_along.max() - unit_step) / unit_step)
        response.linear_settle_time = _settle_time(times, settled(predicted, linear_target))
        same_along = same_loop @ direction * scale
        response.model_mismatch = float(np.max(np.abs(linear_along - same_along)) / unit_step)
        stack_model = linear_along
        if ramped is not None:
            stack_model = ramped @ direction * scale
            response.along_ramped = stack_model.tolist()
        response.stack_mismatch = float(np.max(np.abs(stack_model - along)) / unit_step)
    tol = criteria.unit_step_tolerance
    unit_word = "m" if kind == "translation" else "deg"
    if not abs(response.final - unit_step) <= tol * unit_step:
        response.failures.append(f"moved {response.final:.4g} {unit_word}, not "
                                 f"{unit_step:g} +- {100 * tol:.0f}%")
    if kind == "translation" and not response.off_axis <= criteria.max_off_axis:
        response.failures.append(f"{1000 * response.off_axis:.1f} mm off-axis > "
                                 f"{1000 * criteria.max_off_axis:.1f} mm")
    if not response.settle_time <= criteria.max_settle_time:
        response.failures.append(f"settled in {response.settle_time:.2f} s > "
                                 f"{criteria.max_settle_time:g} s")
    if predicted is None:
        response.failures.append("no joint solution for the target: no linear prediction")
    elif not response.model_mismatch <= criteria.max_model_mismatch:
        response.failures.append(f"linear model off by {100 * response.model_mismatch:.1f}% of "
                                 f"the step > {100 * criteria.max_model_mismatch:.0f}%")
    return response
