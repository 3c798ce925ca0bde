"""Local stability of an arm's closed loop: Drake linearizes the loop
(FirstOrderTaylorApproximation, AutoDiffXd through the plant and the
controllers) at the home pose and at points of the workspace box, and the
eigenvalues of A give the modes: decay rate -Re(lambda), natural frequency
|lambda| and damping ratio -Re(lambda)/|lambda|.

For the Cartesian impedance controller the designed behaviour is a task-space
second-order system (omega, zeta) in every direction; the linear model's
task-space stiffness and damping, J A_qq J^+ and J A_qv J^+, are compared with
it. The joint-PD loops have no task-space design; their modes are reported
against the decoupled per-joint estimate sqrt(kp / M_ii).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import InputPortSelection, OutputPortSelection
from pydrake.systems.primitives import FirstOrderTaylorApproximation

from showharness_drake.analysis.closed_loop import (
    build_closed_loop, equilibrium_configuration, tool_pose)
from showharness_drake.analysis.criteria import Criteria
from showharness_drake.analysis.operating_points import OperatingPoint, grid_points
from showharness_drake.scenario import ArmConfig, Scenario, controller_name
from showharness_drake.station.arm_models import make_control_plant
from showharness_drake.station.controllers.builders import controller_stack


@dataclasses.dataclass
class PointStability:
    name: str
    position: list[float]
    reached: bool                     # False: no joint solution holds the tool there
    eigenvalues: list[complex] = dataclasses.field(default_factory=list)
    decay_rate: float = float("nan")          # min -Re(lambda)
    worst_damping_ratio: float = float("nan")  # min -Re/|lambda| over all modes
    equilibrium_residual: float = float("nan")  # |xdot| at the point (0 at an equilibrium)
    task_frequencies: list[float] = dataclasses.field(default_factory=list)   # rad/s
    task_damping_ratios: list[float] = dataclasses.field(default_factory=list)
    failures: list[str] = dataclasses.field(default_factory=list)

    @property
    def passed(self) -> bool:
        return self.reached and not self.failures


@dataclasses.dataclass
class StabilityResult:
    arm: str
    controller: str
    model: str
    omitted: list[str]
    design: dict                      # designed omega/zeta, or per-joint estimates
    points: list[PointStability]
    seconds: float

    @property
    def passed(self) -> bool:
        reached = [p for p in self.points if p.reached]
        return bool(reached) and all(p.passed for p in reached)

    def verdict(self) -> str:
        reached = [p for p in self.points if p.reached]
        failed = [p for p in reached if not p.passed]
        skipped = len(self.points) - len(reached)
        worst = min((p.worst_damping_ratio for p in reached), default=float("nan"))
        slowest = min((p.decay_rate for p in reached), default=float("nan"))
        head = "PASS" if self.passed else "FAIL"
        text = (f"{head} stability [{self.arm}, {self.controller}]: {len(reached)} points, "
                f"worst damping ratio {worst:.3f}, slowest decay {slowest:.2f} 1/s")
        if skipped:
            text += f", {skipped} points without a joint solution skipped"
        if failed:
            text += f"; failing: {failed[0].name}: {failed[0].failures[0]}"
            if len(failed) > 1:
                text += f" (+{len(failed) - 1} more points)"
        return text


def linearize_at(scenario: Scenario, arm: ArmConfig, q_op):
    """(LinearSystem, ClosedLoop, |xdot|) of the arm's loop held at q_op, v = 0."""
    loop = build_closed_loop(scenario, arm, q_op)
    context = loop.diagram.CreateDefaultContext()
    plant_context = loop.plant.GetMyContextFromRoot(context)
    loop.plant.SetPositions(plant_context, q_op)
    loop.plant.SetVelocities(plant_context, np.zeros(loop.plant.num_velocities()))
    residual = float(np.max(np.abs(loop.diagram.EvalTimeDerivatives(context).CopyToVector())))
    # Not Linearize: it refuses a point whose |xdot| exceeds 1e-6, and the IK
    # solver leaves up to a few 1e-6 at some points; the residual is reported.
    linear = FirstOrderTaylorApproximation(loop.diagram, context, InputPortSelection.kNoInput,
                                           OutputPortSelection.kNoOutput)
    return linear, loop, residual


def modes(eigenvalues: np.ndarray) -> tuple[float, float]:
    """(slowest decay rate, worst damping ratio) of a set of eigenvalues."""
    magnitude = np.abs(eigenvalues)
    ratio = np.where(magnitude > 1e-12, -eigenvalues.real / np.maximum(magnitude, 1e-12), 1.0)
    return float(np.min(-eigenvalues.real)), float(np.min(ratio))


def task_space_modes(A: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequencies and damping ratios of the task-space error
    dynamics the linear model implies: with q'' = A_qq dq + A_qv dv, the task
    acceleration J q'' = -K (J dq) - D (J dq') has K = -J A_qq J^+, D = -J A_qv J^+
    (exact for a dynamically consistent controller); frequencies from K's
    eigenvalues, damping from D in K's eigenbasis."""
    n = A.shape[0] // 2
    J_pinv = np.linalg.pinv(J)
    K = -J @ A[n:, :n] @ J_pinv
    D = -J @ A[n:, n:] @ J_pinv
    K = 0.5 * (K + K.T)
    stiffness, basis = np.linalg.eigh(K)
    omega = np.sqrt(np.maximum(stiffness, 0.0))
    damping = np.einsum("ij,ik,kj->j", basis, D, basis)
    zeta = np.where(omega > 0, damping / (2 * np.maximum(omega, 1e-12)), np.nan)
    return omega, zeta


def _design(arm: ArmConfig, control_plant, q_home) -> dict:
    cfg = arm.controller
    if controller_stack(cfg).pose_setpoint:   # designed in task space
        return {"translational_frequency": cfg.translational_frequency,
                "rotational_frequency": cfg.rotational_frequency,
                "damping_ratio": cfg.damping_ratio}
    context = control_plant.CreateDefaultContext()
    control_plant.SetPositions(context, q_home)
    inertia = np.diag(control_plant.CalcMassMatrix(context))
    kp, kd = np.asarray(cfg.joint_kp, float), np.asarray(cfg.joint_kd, float)
    # A joint alone (others locked) at home: a mass-spring-damper with M_ii.
    return {"joint_kp": kp.tolist(), "joint_kd": kd.tolist(),
            "per_joint_frequency_at_home": np.sqrt(kp / inertia).tolist(),
            "per_joint_damping_ratio_at_home": (kd / (2 * np.sqrt(kp * inertia))).tolist()}


def check_stability(scenario: Scenario, arm: ArmConfig, criteria: Criteria,
                    grid: int = 2) -> StabilityResult:
    start = time.perf_counter()
    control_plant = make_control_plant(scenario, arm)
    X_home = tool_pose(control_plant, arm.tcp_frame, arm.home)
    cfg = arm.controller
    points = []
    model, omitted = "", []
    for op in grid_points(arm.embodiment, X_home, grid):
        point = _check_point(scenario, arm, control_plant, op, criteria)
        if point is None:
            points.append(PointStability(op.name, list(op.X.translation()), reached=False))
            continue
        point, model, omitted = point
        points.append(point)
    return StabilityResult(arm.name, controller_name(cfg), model, omitted,
                           _design(arm, control_plant, arm.home), points,
                           time.perf_counter() - start)


def _check_point(scenario, arm, control_plant, op: OperatingPoint, criteria: Criteria):
    q_op = (np.asarray(arm.home, float) if op.name == "home" else
            equilibrium_configuration(control_plant, arm.tcp_frame, op.X, arm.home))
    if q_op is None:
        return None
    linear, loop, residual = linearize_at(scenario, arm, q_op)
    eigenvalues = np.linalg.eigvals(linear.A())
    decay, worst = modes(eigenvalues)
    point = PointStability(op.name, list(op.X.translation()), True,
                           eigenvalues=[complex(e) for e in eigenvalues], decay_rate=decay,
                           worst_damping_ratio=worst, equilibrium_residual=residual)
    if decay <= 0:
        point.failures.append(f"unstable: an eigenvalue has Re = {-decay:.3g} >= 0")
    elif decay < criteria.min_decay_rate:
        point.failures.append(f"a mode decays at {decay:.3g} 1/s < {criteria.min_decay_rate}")
    if worst < criteria.min_damping_ratio:
        point.failures.append(f"under-damped: damping ratio {worst:.3f} < "
                              f"{criteria.min_damping_ratio}")
    cfg = arm.controller
    if controller_stack(cfg).pose_setpoint:   # designed in task space
        context = control_plant.CreateDefaultContext()
        control_plant.SetPositions(context, q_op)
        world = control_plant.world_frame()
        J = control_plant.CalcJacobianSpatialVelocity(
            context, JacobianWrtVariable.kV, control_plant.GetFrameByName(arm.tcp_frame),
            np.zeros(3), world, world)
        omega, zeta = task_space_modes(linear.A(), J)
        point.task_frequencies, point.task_damping_ratios = omega.tolist(), zeta.tolist()
        designed = [cfg.rotational_frequency] * 3 + [cfg.translational_frequency] * 3
        # eigh sorts; compare the sorted spectra (both ends of the design).
        low, high = min(designed), max(designed)
        tol = criteria.frequency_tolerance
        if omega.min() < (1 - tol) * low or omega.max() > (1 + tol) * high:
            point.failures.append(
                f"task-space frequencies {omega.min():.1f}..{omega.max():.1f} rad/s outside "
                f"the designed {low:g}..{high:g} rad/s +- {100 * tol:.0f}%")
        if np.nanmin(zeta) < (1 - criteria.damping_tolerance) * cfg.damping_ratio:
            point.failures.append(
                f"task-space damping ratio {np.nanmin(zeta):.3f} below the designed "
                f"{cfg.damping_ratio:g} - {100 * criteria.damping_tolerance:.0f}%")
    return point, loop.model, loop.omitted
