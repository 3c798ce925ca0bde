#!/usr/bin/env python3
"""Figures for the AgileX Piper model (models/agilex/piper.sdf) and its
controller: differential IK streaming joint targets to the plant's own joint
PD actuators. Prints a report; asserts nothing.

    .venv/bin/python bench/check_piper.py [--kp ...] [--kd ...]
        [--no-gravity-feedforward] [--skip workspace units grasp]
        [--objects block banana ...]

1. the model: masses, joint limits;
2. the home posture by IK (tool straight down over the table in front of the
   base, elbow up) and the TCP pose it gives;
3. workspace: the 2 cm cells where the tool can point straight down (reach
   check of station/reach.py), the largest box of them with its floor at the
   table floor, and how far the tool tilts / turns from home before a wrist
   limit blocks it;
4. units from home: the Cartesian setpoint stepped 2 cm along each axis and
   15 deg about each axis; along / off-axis displacement and settle time with
   the decision system's criterion (1 mm, 0.5 deg, 1 cm/s, every 20 ms);
5. grasps: the 4 cm block and each catalogue object that fits the 70 mm
   opening, descended onto, squeezed, lifted 10 cm and held.

Plant: time step 1/150 s, hydroelastic_with_fallback, lagged (as
diagrams/franka_sim.yaml), the table welded with its half-space top, the
Piper's base at the origin (the table edge).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsIntegrator, DifferentialInverseKinematicsParameters,
    InverseKinematics)
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import PdControllerGains
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from showharness_drake.paths import MODELS_DIR
from showharness_drake.scenario import SupportSurface
from showharness_drake.station.arm_models import control_plant_at_origin
from showharness_drake.station.reach import ReachabilityCheck
from showharness_drake.station.sim_station import add_support_surface

PIPER_URL = "package://showharness_models/agilex/piper.sdf"
OBJECT_URL = "package://showharness_models/objects/{}.sdf"
ARM_JOINTS = [f"piper_joint{i}" for i in range(1, 7)]
FINGER_JOINTS = ["piper_finger_joint1", "piper_finger_joint2"]
TCP = "piper_tcp"
TIME_STEP = 1 / 150
DIFF_IK_STEP = 0.005
CHECK_PERIOD = 0.02
OPEN_WIDTH = 0.07
# Tool straight down, the fingers closing along world y (joint 6 near 0).
R_DOWN = RotationMatrix.MakeYRotation(np.pi)
HOME_TCP = np.array([0.22, 0.0, 0.06])
HOME_GUESS = np.radians([0.0, 100.0, -60.0, 0.0, 55.0, 0.0])   # elbow up
TABLE_FLOOR = 0.02        # lowest TCP height: the fingertips are 15 mm below it

KP = [300.0, 300.0, 300.0, 60.0, 60.0, 30.0]
KD = [12.0, 12.0, 12.0, 2.0, 2.0, 1.0]
GRIPPER_KP, GRIPPER_KD, GRIPPER_FORCE = 800.0, 10.0, 30.0   # on the width, as the Panda's

# Catalogue objects that fit the 70 mm opening: (name, closing axis in the
# object's frame or None for any, TCP height over the object's frame).
GRASPS = [("block", "x", 0.0), ("blue_block", "x", 0.0), ("small_block", "x", None),
          ("banana", "x", None), ("carrot", "y", 0.020), ("chess_piece", None, None),
          ("cup", None, None), ("letter_h", "x", None), ("peg", None, None),
          ("teddy_bear", "y", None), ("tennis_ball", None, None)]
CENTRED = {"block", "blue_block"}         # frames at the cube's centre, not its bottom


def add_piper(plant: MultibodyPlant, parser: Parser):
    (piper,) = parser.AddModelsFromUrl(PIPER_URL)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("piper_link0", piper))
    return piper


def make_parser(plant):
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(MODELS_DIR / "package.xml"))
    return parser


def make_control_plant() -> MultibodyPlant:
    """The arm alone with the fingers welded: the station's own control plant."""
    return control_plant_at_origin(PIPER_URL, "piper_link0", ARM_JOINTS, FINGER_JOINTS)


def tcp_pose(control_plant, q) -> RigidTransform:
    ctx = control_plant.CreateDefaultContext()
    control_plant.SetPositions(ctx, q)
    return control_plant.GetFrameByName(TCP).CalcPoseInWorld(ctx)


# ---------------------------------------------------------------------------
def report_model():
    plant = MultibodyPlant(0.0)
    piper = add_piper(plant, make_parser(plant))
    plant.Finalize()
    print("\n== model ==")
    total = 0.0
    for index in plant.GetBodyIndices(piper):
        body = plant.get_body(index)
        total += body.default_mass()
        print(f"  {body.name():14s} {body.default_mass():5.2f} kg, CoM "
              f"{np.round(body.default_com(), 3)}")
    print(f"  total {total:.2f} kg")
    for name in ARM_JOINTS + FINGER_JOINTS:
        j = plant.GetJointByName(name)
        finger = "finger" in name
        scale = 1000.0 if finger else 180 / np.pi
        print(f"  {name:20s} [{j.position_lower_limits()[0] * scale:8.2f}, "
              f"{j.position_upper_limits()[0] * scale:7.2f}] {'mm' if finger else 'deg'}, "
              f"velocity {j.velocity_upper_limits()[0]:.2f} {'m/s' if finger else 'rad/s'}")


def solve_home(control_plant) -> np.ndarray:
    ik = InverseKinematics(control_plant)
    tcp = control_plant.GetFrameByName(TCP)
    world = control_plant.world_frame()
    ik.AddPositionConstraint(tcp, np.zeros(3), world, HOME_TCP, HOME_TCP)
    ik.AddOrientationConstraint(world, R_DOWN, tcp, RotationMatrix(), 0.0)
    q = ik.q()
    ik.prog().AddQuadraticErrorCost(np.eye(6), HOME_GUESS, q)
    ik.prog().SetInitialGuess(q, HOME_GUESS)
    result = Solve(ik.prog())
    if not result.is_success():
        raise SystemExit(f"error: home posture: IK failed for the TCP at {HOME_TCP}")
    return result.GetSolution(q)


def report_home(control_plant, q_home):
    X = tcp_pose(control_plant, q_home)
    lo, hi = control_plant.GetPositionLowerLimits(), control_plant.GetPositionUpperLimits()
    margin = np.degrees(np.minimum(q_home - lo, hi - q_home))
    ctx = control_plant.CreateDefaultContext()
    control_plant.SetPositions(ctx, q_home)
    elbow = control_plant.GetFrameByName("piper_link3").CalcPoseInWorld(ctx).translation()
    wrist = control_plant.GetFrameByName("piper_link5").CalcPoseInWorld(ctx).translation()
    print("\n== home ==")
    print(f"  q_home = [{', '.join(f'{v:.4f}' for v in q_home)}] rad")
    print(f"         = [{', '.join(f'{v:.2f}' for v in np.degrees(q_home))}] deg")
    print(f"  margin to the limits: [{', '.join(f'{v:.1f}' for v in margin)}] deg")
    print(f"  TCP at {np.round(X.translation(), 4)}, rpy "
          f"{np.round(np.degrees(RollPitchYaw(X.rotation()).vector()), 2)} deg; "
          f"elbow at z {elbow[2]:.3f}, wrist centre at z {wrist[2]:.3f} (elbow up)")


def report_reach_timing(control_plant, q_home):
    """What one unit's reach check costs: reachable targets in the suggested box
    (tool down, yaw within +-30 deg), and blocked ones (each reason's kind)."""
    check = ReachabilityCheck(control_plant, TCP, extra_seeds=[q_home])
    rng = np.random.default_rng(0)
    X_home = tcp_pose(control_plant, q_home)
    times = {"reachable": [], "one unit": [], "out of reach": [], "joint limit": [],
             "orientation": []}
    for _ in range(40):
        p = rng.uniform([0.10, -0.24, 0.02], [0.32, 0.24, 0.08])
        R = RotationMatrix.MakeZRotation(np.radians(rng.uniform(-30, 30))) @ R_DOWN
        start = time.perf_counter()
        result = check.check(RigidTransform(R, p), q_home)
        times["reachable" if result.ok else result.reason.split(":")[0]].append(
            time.perf_counter() - start)
    blocked = [RigidTransform(R_DOWN, [1.0, 0.0, 0.1]),                       # out of reach
               RigidTransform(RotationMatrix.MakeZRotation(np.radians(170)) @ X_home.rotation(),
                              X_home.translation()),                          # joint 6
               RigidTransform(RotationMatrix.MakeYRotation(np.radians(30)) @ X_home.rotation(),
                              X_home.translation())]                          # joint 5
    for X in blocked * 5:
        start = time.perf_counter()
        result = check.check(X, q_home)
        times["reachable" if result.ok else result.reason.split(":")[0]].append(
            time.perf_counter() - start)
    # A unit's own target: 2 cm or 15 deg from home, seeded at home.
    for k in range(3):
        for sign in (1, -1):
            for X in (RigidTransform(X_home.rotation(),
                                     X_home.translation() + sign * 0.02 * np.eye(3)[k]),
                      RigidTransform(_axis_angle(sign * np.eye(3)[k], np.radians(15))
                                     @ X_home.rotation(), X_home.translation())):
                start = time.perf_counter()
                result = check.check(X, q_home)
                times["one unit" if result.ok else result.reason.split(":")[0]].append(
                    time.perf_counter() - start)
    print("\n== reach check cost (one per unit), seeded at home ==")
    print("  reachable: random targets in the suggested box; one unit: the 12 units from home")
    for kind, ts in times.items():
        if ts:
            print(f"  {kind:12s} {len(ts):3d} checks: median {np.median(ts) * 1e3:5.1f} ms, "
                  f"max {np.max(ts) * 1e3:5.1f} ms")


def report_workspace(control_plant, q_home):
    check = ReachabilityCheck(control_plant, TCP, extra_seeds=[q_home])
    xs = np.round(np.arange(0.0, 0.70001, 0.02), 3)
    ys = np.round(np.arange(0.0, 0.60001, 0.02), 3)
    zs = np.round(np.arange(0.0, 0.50001, 0.02), 3)
    ok = np.zeros((len(xs), len(ys), len(zs)), bool)
    j5 = np.full(ok.shape, np.nan)
    start = time.perf_counter()
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            seed = q_home.copy()
            seed[0] = seed[5] = np.arctan2(y, max(x, 1e-3))
            for k, z in enumerate(zs):
                q = check.solution(RigidTransform(R_DOWN, [x, y, z]), seed)
                if q is not None:
                    ok[i, j, k], j5[i, j, k], seed = True, q[4], q
    elapsed = time.perf_counter() - start
    # The arm is mirror-symmetric about its x-z plane: y >= 0 stands for both.
    full = np.concatenate([ok[:, :0:-1, :], ok], axis=1)
    print("\n== workspace: tool straight down (fingers along y), 2 cm cells ==")
    print(f"  {ok.size} cells with y >= 0 checked in {elapsed:.1f} s "
          f"({elapsed / ok.size * 1e3:.2f} ms per cell); {ok.sum()} reachable")
    for k, z in enumerate(zs):
        if ok[:, :, k].any():
            ii, jj = np.nonzero(ok[:, :, k])
            at_y0 = xs[ok[:, 0, k]]
            print(f"  z {z:.2f}: x in [{xs[ii].min():.2f}, {xs[ii].max():.2f}], |y| <= "
                  f"{ys[jj].max():.2f}; on y = 0: x in "
                  + (f"[{at_y0.min():.2f}, {at_y0.max():.2f}]" if len(at_y0) else "none")
                  + f"; joint 5 {np.degrees(np.nanmin(j5[:, :, k])):.0f}.."
                  f"{np.degrees(np.nanmax(j5[:, :, k])):.0f} deg")
    k0 = int(np.argmin(np.abs(zs - TABLE_FLOOR)))
    ny = len(ys)
    best = None
    for k1 in range(k0, len(zs)):
        for i0 in range(len(xs)):
            for i1 in range(i0, len(xs)):
                for jj in range(ny):
                    if not full[i0:i1 + 1, ny - 1 - jj:ny + jj, k0:k1 + 1].all():
                        break
                    volume = (xs[i1] - xs[i0]) * 2 * ys[jj] * (zs[k1] - zs[k0])
                    if best is None or volume > best[0] + 1e-12:
                        best = (volume, xs[i0], xs[i1], ys[jj], zs[k1])
    if best is not None:
        v, x0, x1, y1, z1 = best
        print(f"  largest all-reachable box with its floor at z = {zs[k0]:.2f}: x in "
              f"[{x0:.2f}, {x1:.2f}], y in [{-y1:.2f}, {y1:.2f}], z in [{zs[k0]:.2f}, "
              f"{z1:.2f}] ({v * 1e3:.2f} litres)")

    print("\n== orientation from home (reach check, 1 deg steps until blocked) ==")
    X_home = tcp_pose(control_plant, q_home)
    for label, axis in (("about world x (tilt across the arm)", [1, 0, 0]),
                        ("about world y (tilt toward/away from the base)", [0, 1, 0]),
                        ("about the tool axis (yaw)", [0, 0, 1])):
        for sign in (+1, -1):
            seed, last, reason = q_home, 0, ""
            for deg in range(1, 181):
                R_turn = _axis_angle(axis, np.radians(sign * deg))
                if axis == [0, 0, 1]:   # about the tool's own axis, in the world
                    R_target = X_home.rotation() @ R_turn
                else:
                    R_target = R_turn @ X_home.rotation()
                result = check.check(RigidTransform(R_target, X_home.translation()), seed)
                if not result.ok:
                    reason = result.reason
                    break
                seed, last = result.q, deg
            print(f"  {label}, {'+' if sign > 0 else '-'}: reachable to {sign * last:+d} deg; "
                  f"next blocked: {reason or 'never (180 deg)'}")


def _axis_angle(axis, angle) -> RotationMatrix:
    return RotationMatrix(AngleAxis(angle, np.asarray(axis, float)))


# ---------------------------------------------------------------------------
class GravityFeedforward(LeafSystem):
    """tau = -tau_g(q) of the arm joints into the actuation input, which the
    plant adds to its PD actuators' torque (fingers: 0)."""

    def __init__(self, control_plant, plant, instance):
        super().__init__()
        self._control_plant = control_plant
        self._ctx = control_plant.CreateDefaultContext()
        self._arm_q = [plant.GetJointByName(j, instance).position_start() for j in ARM_JOINTS]
        self._nu = plant.num_actuated_dofs(instance)
        self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self.DeclareVectorOutputPort("actuation", self._nu, self._calc)

    def _calc(self, context, output):
        x = self.get_input_port(0).Eval(context)
        self._control_plant.SetPositions(self._ctx, x[self._arm_q])
        tau = np.zeros(self._nu)
        tau[:6] = -self._control_plant.CalcGravityGeneralizedForces(self._ctx)
        output.SetFromVector(tau)


class DesiredState(LeafSystem):
    """[q_d; v_d] in the Piper's actuator order from the diff-IK joint targets
    (v_d from their finite difference) and the gripper width (each finger w / 2)."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("q_arm", 6)
        self.DeclareVectorInputPort("width", 1)
        self._prev = self.DeclareDiscreteState(6)
        self._rate = self.DeclareDiscreteState(6)
        self.DeclarePeriodicDiscreteUpdateEvent(DIFF_IK_STEP, 0.0, self._update)
        self.DeclareVectorOutputPort("desired_state", 16, self._calc)

    def _update(self, context, state):
        q = self.get_input_port(0).Eval(context)
        prev = context.get_discrete_state(self._prev).get_value()
        first = context.get_time() == 0.0
        state.get_mutable_vector(self._rate).SetFromVector(
            np.zeros(6) if first else (q - prev) / DIFF_IK_STEP)
        state.get_mutable_vector(self._prev).SetFromVector(q)

    def _calc(self, context, output):
        q = self.get_input_port(0).Eval(context)
        w = self.get_input_port(1).Eval(context)[0]
        v = context.get_discrete_state(self._rate).get_value()
        output.SetFromVector(np.concatenate([q, [w / 2, w / 2], v, [0.0, 0.0]]))


def build(control_plant, q_home, objects=(), kp=KP, kd=KD, gravity=True,
          force=GRIPPER_FORCE):
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=TIME_STEP, contact_model="hydroelastic_with_fallback",
        discrete_contact_approximation="lagged"), builder)
    parser = make_parser(plant)
    (table,) = parser.AddModelsFromUrl(OBJECT_URL.format("table"))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table_top", table))
    add_support_surface(plant, SupportSurface())
    piper = add_piper(plant, parser)
    bodies = []
    for name in objects:
        (model,) = parser.AddModelsFromUrl(OBJECT_URL.format(name))
        bodies.append(plant.GetBodyByName(name, model))
    first, second = (plant.GetJointByName(j, piper) for j in FINGER_JOINTS)
    plant.AddCouplerConstraint(first, second, gear_ratio=1.0)
    for index in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(index)
        name = actuator.joint().name()
        if name in FINGER_JOINTS:
            # Per finger q = w / 2: the width's gains double on each finger.
            actuator.set_controller_gains(PdControllerGains(p=2 * GRIPPER_KP, d=2 * GRIPPER_KD))
            actuator.set_effort_limit(force)
        else:
            i = ARM_JOINTS.index(name)
            actuator.set_controller_gains(PdControllerGains(p=kp[i], d=kd[i]))
    plant.Finalize()

    params = DifferentialInverseKinematicsParameters(6, 6)
    params.set_nominal_joint_position(q_home)
    params.set_joint_position_limits((control_plant.GetPositionLowerLimits(),
                                      control_plant.GetPositionUpperLimits()))
    vlim = control_plant.GetVelocityUpperLimits()
    params.set_joint_velocity_limits((-vlim, vlim))
    ik = builder.AddSystem(DifferentialInverseKinematicsIntegrator(
        control_plant, control_plant.world_frame(), control_plant.GetFrameByName(TCP),
        DIFF_IK_STEP, params))
    arm_state = builder.AddSystem(ArmState(plant, piper))
    builder.Connect(plant.get_state_output_port(), arm_state.get_input_port())
    builder.Connect(arm_state.get_output_port(), ik.GetInputPort("robot_state"))
    desired = builder.AddSystem(DesiredState())
    builder.Connect(ik.GetOutputPort("joint_positions"), desired.get_input_port(0))
    builder.Connect(desired.get_output_port(), plant.get_desired_state_input_port(piper))
    if gravity:
        ff = builder.AddSystem(GravityFeedforward(control_plant, plant, piper))
        builder.Connect(plant.get_state_output_port(), ff.get_input_port())
        builder.Connect(ff.get_output_port(), plant.get_actuation_input_port(piper))
    else:
        zero = builder.AddSystem(ConstantVectorSource(np.zeros(8)))
        builder.Connect(zero.get_output_port(), plant.get_actuation_input_port(piper))
    builder.ExportInput(ik.GetInputPort("X_AE_desired"), "setpoint")
    builder.ExportInput(desired.get_input_port(1), "width")
    diagram = builder.Build()
    return diagram, plant, piper, bodies


class ArmState(LeafSystem):
    """The six arm joints' [q; v] out of the full plant state."""

    def __init__(self, plant, instance):
        super().__init__()
        nq = plant.num_positions()
        q = [plant.GetJointByName(j, instance).position_start() for j in ARM_JOINTS]
        v = [nq + plant.GetJointByName(j, instance).velocity_start() for j in ARM_JOINTS]
        self._rows = q + v
        self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self.DeclareVectorOutputPort("arm_state", 12, self._calc)

    def _calc(self, context, output):
        output.SetFromVector(self.get_input_port(0).Eval(context)[self._rows])


class Rig:
    """A simulator of `build`'s diagram with the arm at home, fingers open."""

    def __init__(self, control_plant, q_home, **kw):
        self.diagram, self.plant, self.piper, self.bodies = build(control_plant, q_home, **kw)
        self.sim = Simulator(self.diagram)
        self.ctx = self.sim.get_mutable_context()
        self.pctx = self.plant.GetMyMutableContextFromRoot(self.ctx)
        q = self.plant.GetPositions(self.pctx, self.piper)
        q[:6], q[6:] = q_home, OPEN_WIDTH / 2
        self.plant.SetPositions(self.pctx, self.piper, q)
        self.tcp = self.plant.GetFrameByName(TCP, self.piper)
        self.set(self.X(), OPEN_WIDTH)

    def X(self) -> RigidTransform:
        return self.tcp.CalcPoseInWorld(self.pctx)

    def set(self, X_setpoint, width=None):
        self.diagram.GetInputPort("setpoint").FixValue(self.ctx, AbstractValue.Make(X_setpoint))
        if width is not None:
            self.diagram.GetInputPort("width").FixValue(self.ctx, [width])

    def advance(self, t):
        self.sim.AdvanceTo(t)

    @property
    def t(self):
        return self.ctx.get_time()


# ---------------------------------------------------------------------------
def settle_after_step(rig, X_d, limit=2.0):
    """Steps the setpoint to X_d; the first 20 ms check at which the TCP is within
    1 mm and 0.5 deg of it and moving slower than 1 cm/s (the decision system's
    criterion), or None; the pose then, and the wall time per simulated second."""
    t0 = rig.t
    rig.set(X_d)
    prev = rig.X().translation()
    start = time.perf_counter()
    settled, X_settled = None, None
    while rig.t < t0 + limit - 1e-9:
        rig.advance(rig.t + CHECK_PERIOD)
        X = rig.X()
        speed = np.linalg.norm(X.translation() - prev) / CHECK_PERIOD
        prev = X.translation()
        err = np.linalg.norm(X.translation() - X_d.translation())
        rot = np.degrees(abs(X_d.rotation().InvertAndCompose(X.rotation()).ToAngleAxis().angle()))
        if err < 1e-3 and rot < 0.5 and speed < 0.01:
            settled, X_settled = rig.t - t0, X
            break
    return settled, (X_settled or rig.X()), (time.perf_counter() - start) / (rig.t - t0)


def report_units(control_plant, q_home, kp, kd, gravity):
    print(f"\n== units from home: Kp {kp}, Kd {kd} (N m/rad, N m s/rad), gravity "
          f"feed-forward {'on' if gravity else 'off'} ==")
    print(f"  {'unit':10s} {'along':>9s} {'off-axis':>9s} {'settled':>8s}  {'max |q - q_home|':>16s}")
    rig0 = None
    steps = [(f"{s}{a}", "move", k, s) for k, a in enumerate("xyz") for s in "+-"]
    steps += [(f"rot {s}{a}", "rot", k, s) for k, a in enumerate("xyz") for s in "+-"]
    for label, kind, k, s in steps:
        rig = Rig(control_plant, q_home, kp=kp, kd=kd, gravity=gravity)
        rig.advance(0.5)                  # let it take its weight
        X0 = rig.X()
        sign = 1.0 if s == "+" else -1.0
        axis = np.eye(3)[k] * sign
        if kind == "move":
            X_d = RigidTransform(X0.rotation(), X0.translation() + 0.02 * axis)
        else:                             # about the world axis through the TCP
            X_d = RigidTransform(_axis_angle(axis, np.radians(15)) @ X0.rotation(),
                                 X0.translation())
        t_settle, X1, _ = settle_after_step(rig, X_d)
        d = X1.translation() - X0.translation()
        q = rig.plant.GetPositions(rig.pctx, rig.piper)[:6]
        if kind == "move":
            along = d @ axis
            off = np.linalg.norm(d - along * axis)
            print(f"  {label:10s} {along * 100:7.2f}cm {off * 1000:7.2f}mm "
                  + (f"{t_settle:7.2f}s" if t_settle is not None else "   never")
                  + f"  {np.degrees(np.max(np.abs(q - q_home))):10.1f} deg")
        else:
            angle = np.degrees(X0.rotation().InvertAndCompose(X1.rotation()).ToAngleAxis().angle())
            print(f"  {label:10s} {angle:6.2f}deg {np.linalg.norm(d) * 1000:7.2f}mm "
                  + (f"{t_settle:7.2f}s" if t_settle is not None else "   never")
                  + f"  {np.degrees(np.max(np.abs(q - q_home))):10.1f} deg")
        rig0 = rig
    # Cost of the loop: simulated seconds per wall second while holding still.
    rig0.advance(rig0.t + 0.1)
    start = time.perf_counter()
    rig0.advance(rig0.t + 2.0)
    print(f"  holding still: {2.0 / (time.perf_counter() - start):.1f}x real time "
          f"(plant, diff IK, no cameras)")


# ---------------------------------------------------------------------------
def go(rig, X_from: RigidTransform, X_to: RigidTransform, speed=0.10):
    """Streams setpoints from X_from to X_to every 20 ms at `speed` (m/s; the
    orientation turns in step, at most 60 deg/s), then waits 0.3 s."""
    distance = np.linalg.norm(X_to.translation() - X_from.translation())
    angle = abs(X_from.rotation().InvertAndCompose(X_to.rotation()).ToAngleAxis().angle())
    n = max(1, int(np.ceil(max(distance / speed, angle / np.radians(60)) / CHECK_PERIOD)))
    q_from = X_from.rotation().ToQuaternion()
    q_to = X_to.rotation().ToQuaternion()
    for k in range(1, n + 1):
        s = k / n
        rig.set(RigidTransform(RotationMatrix(q_from.slerp(s, q_to)),
                               (1 - s) * X_from.translation() + s * X_to.translation()))
        rig.advance(rig.t + CHECK_PERIOD)
    rig.advance(rig.t + 0.3)


def grasp_plan(check, q_home, p_grasp, lift):
    """The least forward tilt (0, 10, .. 60 deg about world y, the tool's axis
    leaning away from the base; the fingers still close along y) at which the
    pre-grasp 6 cm back along the tool axis, the grasp and the lifted pose all
    pass the reach check. Returns (tilt_deg, X_pre, X_grasp, X_lift) or None."""
    for tilt in range(0, 61, 10):
        R = RotationMatrix.MakeYRotation(-np.radians(tilt)) @ R_DOWN
        approach = R.matrix()[:, 2]
        X_grasp = RigidTransform(R, p_grasp)
        X_pre = RigidTransform(R, p_grasp - 0.06 * approach)
        X_lift = RigidTransform(R, p_grasp + [0.0, 0.0, lift])
        seed, ok = q_home, True
        for X in (X_pre, X_grasp, X_lift):
            q = check.solution(X, seed)
            if q is None:
                ok = False
                break
            seed = q
        if ok:
            return tilt, X_pre, X_grasp, X_lift
    return None


def report_grasps(control_plant, q_home, names, kp, kd, gravity, force):
    lift = 0.10
    print(f"\n== grasps: object at home's x, y; approach along the tool axis, close with "
          f"{force:g} N per finger, lift {lift * 100:.0f} cm, hold 1 s ==")
    print("  tilt: the tool leans forward by this much where straight down cannot reach "
          "the pre-grasp or the lifted pose (joint 5's limit)")
    check = ReachabilityCheck(control_plant, TCP, extra_seeds=[q_home])
    X_home = tcp_pose(control_plant, q_home)
    xy = X_home.translation()[:2]
    for name, axis, z_tcp in GRASPS:
        if name not in names:
            continue
        rig = Rig(control_plant, q_home, objects=[name], kp=kp, kd=kd, gravity=gravity,
                  force=force)
        body = rig.bodies[0]
        model = body.model_instance()
        if rig.plant.HasFrameNamed("grasp", model):
            p_OG = rig.plant.GetFrameByName("grasp", model).GetFixedPoseInBodyFrame().translation()
        else:
            p_OG = np.zeros(3)
        if z_tcp is not None:
            p_OG[2] = z_tcp
        # The fingers close along world y: turn the object's closing axis onto y.
        R_WO = RotationMatrix.MakeZRotation({"x": np.pi / 2, "y": 0.0, None: 0.0}[axis])
        base_z = 0.02 if name in CENTRED else 0.0
        p_WO = np.array([xy[0], xy[1], base_z]) - R_WO @ np.array([p_OG[0], p_OG[1], 0.0])
        p_grasp = np.array([xy[0], xy[1], base_z + p_OG[2]])
        plan = grasp_plan(check, q_home, p_grasp, lift)
        if plan is None:
            print(f"  {name:12s} TCP z {p_grasp[2]:.3f}: no tilt up to 60 deg reaches the "
                  f"pre-grasp, grasp and lifted poses")
            continue
        tilt, X_pre, X_grasp, X_lift = plan
        # Start clear of the object: the pre-grasp pose is set before it appears.
        rig.plant.SetFreeBodyPose(rig.pctx, body, RigidTransform(R_WO, p_WO + [0, 0, 1.0]))
        go(rig, rig.X(), X_pre)
        rig.plant.SetFreeBodyPose(rig.pctx, body, RigidTransform(R_WO, p_WO))
        rig.plant.SetFreeBodySpatialVelocity(rig.pctx, body, SpatialVelocity.Zero())
        rig.advance(rig.t + 0.3)
        go(rig, rig.X(), X_grasp, speed=0.05)
        rig.set(X_grasp, 0.0)
        rig.advance(rig.t + 0.6)
        q = rig.plant.GetPositions(rig.pctx, rig.piper)
        width = q[6] + q[7]
        X_WB0 = body.EvalPoseInWorld(rig.pctx)
        p_TB0 = rig.X().inverse() @ X_WB0.translation()
        go(rig, X_grasp, X_lift, speed=0.05)
        rig.advance(rig.t + 0.7)
        X_WB1 = body.EvalPoseInWorld(rig.pctx)
        p_TB1 = rig.X().inverse() @ X_WB1.translation()
        rise = X_WB1.translation()[2] - X_WB0.translation()[2]
        slip = np.linalg.norm(p_TB1 - p_TB0)
        held = rise > lift - 0.01 and slip < 0.01
        print(f"  {name:12s} TCP z {p_grasp[2]:.3f}, tilt {tilt:2d} deg: closed to "
              f"{width * 1000:5.1f} mm, rose {rise * 1000:5.1f} mm of {lift * 1000:.0f}, "
              f"slip {slip * 1000:5.2f} mm -> {'HELD' if held else 'NOT held'}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--kp", type=float, nargs=6, default=KP)
    ap.add_argument("--kd", type=float, nargs=6, default=KD)
    ap.add_argument("--no-gravity-feedforward", dest="gravity", action="store_false")
    ap.add_argument("--force", type=float, default=GRIPPER_FORCE, help="grasp force per finger (N)")
    ap.add_argument("--skip", nargs="*", default=[], choices=["workspace", "units", "grasp"])
    ap.add_argument("--objects", nargs="+", default=[g[0] for g in GRASPS])
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}; plant time step {TIME_STEP:.5f} s, lagged, "
          f"hydroelastic_with_fallback; diff IK every {DIFF_IK_STEP} s")
    control_plant = make_control_plant()
    report_model()
    q_home = solve_home(control_plant)
    report_home(control_plant, q_home)
    report_reach_timing(control_plant, q_home)
    if "workspace" not in args.skip:
        report_workspace(control_plant, q_home)
    if "units" not in args.skip:
        report_units(control_plant, q_home, args.kp, args.kd, args.gravity)
    if "grasp" not in args.skip:
        report_grasps(control_plant, q_home, args.objects, args.kp, args.kd, args.gravity,
                      args.force)


if __name__ == "__main__":
    main()
