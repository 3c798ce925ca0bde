#!/usr/bin/env python3
"""Sanity checks for the models in models/ (prints figures, renders a PNG).

    .venv/bin/python bench/check_models.py [--time-step 0.002]
        [--approx lagged] [--squeeze 30] [--png /tmp/check_models.png]
        [--no-render]

1. parses panda + table + block + plate through package://showharness_models,
   prints num_positions, num_actuators and joint limits;
2. prints the world pose of panda::panda_tcp at the home configuration;
3. renders a 320x240 colour image (RenderEngineVtk) to --png;
4. grasp test: arm held by joint PD + gravity compensation along IK
   waypoints; descend onto the block, squeeze with a constant finger force,
   lift 10 cm, report block height / finger width / slip / sim speed.
"""

import argparse
import time
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera,
    LightParameter, MakeRenderEngineVtk, RenderCameraCore,
    RenderEngineVtkParams,
)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig,
)
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.sensors import CameraInfo, RgbdSensor
from pydrake.trajectories import PiecewisePolynomial

from showharness_drake.scenario import SupportSurface
from showharness_drake.station.sim_station import add_support_surface

REPO = Path(__file__).resolve().parents[1]
PKG_XML = REPO / "models" / "package.xml"
PANDA_URL = "package://showharness_models/franka/panda_arm_hand.sdf"
OBJ_URL = "package://showharness_models/objects/{}.sdf"

Q_HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
FINGER_OPEN = 0.04
BLOCK_HALF = 0.02


def add_models(plant):
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(PKG_XML))
    panda = parser.AddModelsFromUrl(PANDA_URL)[0]
    table = parser.AddModelsFromUrl(OBJ_URL.format("table"))[0]
    block = parser.AddModelsFromUrl(OBJ_URL.format("block"))[0]
    plate = parser.AddModelsFromUrl(OBJ_URL.format("plate"))[0]
    plant.WeldFrames(plant.world_frame(),
                     plant.GetFrameByName("panda_link0", panda))
    plant.WeldFrames(plant.world_frame(),
                     plant.GetFrameByName("table_top", table))
    if plant.geometry_source_is_registered():  # the table model only draws
        add_support_surface(plant, SupportSurface())
    return panda, table, block, plate


def make_arm_plant():
    """Arm-only plant (for IK and gravity compensation)."""
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(PKG_XML))
    panda = parser.AddModelsFromUrl(PANDA_URL)[0]
    plant.WeldFrames(plant.world_frame(),
                     plant.GetFrameByName("panda_link0", panda))
    plant.Finalize()
    return plant


def full_q(arm_q, width_each=FINGER_OPEN):
    return np.concatenate([arm_q, [width_each, width_each]])


# ---------------------------------------------------------------------------
def report_plant(plant, panda):
    print("== plant ==")
    print(f"num_positions (whole plant) = {plant.num_positions()}, "
          f"panda = {plant.num_positions(panda)}")
    print(f"num_actuators = {plant.num_actuators()}")
    for i in plant.GetJointIndices(panda):
        j = plant.get_joint(i)
        if j.num_positions() != 1:
            continue
        print(f"  {j.name():22s} [{j.position_lower_limits()[0]:+.4f}, "
              f"{j.position_upper_limits()[0]:+.4f}]  vmax "
              f"{j.velocity_upper_limits()[0]:.3f}  damping "
              f"{j.default_damping():.2f}")
    for a in plant.GetJointActuatorIndices(panda):
        act = plant.get_joint_actuator(a)
        print(f"  actuator {act.name():22s} effort {act.effort_limit():6.1f}"
              f"  reflected inertia {act.default_rotor_inertia() * act.default_gear_ratio() ** 2:.4f}")
    masses = [plant.get_body(b).default_mass()
              for b in plant.GetBodyIndices(panda)]
    print(f"  panda total mass {sum(masses):.3f} kg")


def report_home(arm_plant):
    ctx = arm_plant.CreateDefaultContext()
    arm_plant.SetPositions(ctx, full_q(Q_HOME))
    X = arm_plant.GetFrameByName("panda_tcp").CalcPoseInWorld(ctx)
    rpy = RollPitchYaw(X.rotation())
    z_hand = X.rotation().matrix()[:, 2]
    print("== home ==")
    print(f"  panda_tcp xyz = {np.round(X.translation(), 4)}")
    print(f"  panda_tcp rpy = {np.round(rpy.vector(), 4)}  "
          f"hand z-axis in world = {np.round(z_hand, 4)}")
    ang = np.degrees(np.arccos(np.clip(-z_hand[2], -1, 1)))
    print(f"  approach axis deviates from straight down by {ang:.2f} deg")
    return X


# ---------------------------------------------------------------------------
def look_at(eye, target, up=(0, 0, 1)):
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), eye)


def add_lit_renderer(sg, name="vtk"):
    """A VTK render engine with two sun lights and a camera light."""
    params = RenderEngineVtkParams()
    params.lights = [
        LightParameter(type="directional", frame="world",
                       direction=[-0.5, 0.3, -1.0], intensity=0.6),
        LightParameter(type="directional", frame="world",
                       direction=[0.3, -0.6, -0.4], intensity=0.3),
        LightParameter(type="directional", frame="camera",
                       direction=[0, 0, 1], intensity=0.7),
    ]
    sg.AddRenderer(name, MakeRenderEngineVtk(params))


def render(png_path, block_xyz, plate_xyz, eye=(1.3, 0.0, 0.75),
           target=(0.4, 0.0, 0.25), fov_y_deg=65.0, size=(320, 240),
           q_panda=None):
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=0.002,
                             contact_model="hydroelastic_with_fallback"),
        builder)
    panda, table, block, plate = add_models(plant)
    plant.Finalize()
    add_lit_renderer(sg)
    info = CameraInfo(width=size[0], height=size[1],
                      fov_y=np.radians(fov_y_deg))
    core = RenderCameraCore("vtk", info, ClippingRange(0.05, 10.0),
                            RigidTransform())
    sensor = builder.AddSystem(RgbdSensor(
        parent_id=sg.world_frame_id(),
        X_PB=look_at(eye, target),
        color_camera=ColorRenderCamera(core, False),
        depth_camera=DepthRenderCamera(core, DepthRange(0.05, 10.0))))
    builder.Connect(sg.get_query_output_port(), sensor.query_object_input_port())
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    plant.SetPositions(pctx, panda,
                       full_q(Q_HOME) if q_panda is None else q_panda)
    plant.SetFreeBodyPose(pctx, plant.GetBodyByName("block", block),
                          RigidTransform(block_xyz))
    plant.SetFreeBodyPose(pctx, plant.GetBodyByName("plate", plate),
                          RigidTransform(plate_xyz))
    img = sensor.color_image_output_port().Eval(
        sensor.GetMyContextFromRoot(ctx))
    from PIL import Image
    Image.fromarray(np.array(img.data, copy=True)[:, :, :3]).save(png_path)
    print(f"== render ==\n  wrote {png_path}")


# ---------------------------------------------------------------------------
class PandaPdController(LeafSystem):
    """tau = g(q) + Kp (q_d - q) + Kd (v_d - v) on the arm joints; each finger
    gets a scheduled force (positive opens), no position feedback."""

    def __init__(self, arm_plant, q_traj, finger_force):
        super().__init__()
        self._plant = arm_plant
        self._ctx = arm_plant.CreateDefaultContext()
        self._q_traj = q_traj
        self._qd_traj = q_traj.derivative(1)
        self._finger_force = finger_force
        self._kp = np.array([600, 600, 600, 600, 250, 150, 50.0])
        self._kd = np.array([50, 50, 50, 50, 15, 12, 5.0])
        self.DeclareVectorInputPort("state", 18)
        self.DeclareVectorOutputPort("actuation", 9, self._calc)

    def _calc(self, context, output):
        x = self.get_input_port(0).Eval(context)
        q, v = x[:9], x[9:]
        t = context.get_time()
        self._plant.SetPositions(self._ctx, q)
        tau = -self._plant.CalcGravityGeneralizedForces(self._ctx)
        qd = self._q_traj.value(t).ravel()
        vd = self._qd_traj.value(t).ravel()
        tau[:7] += self._kp * (qd - q[:7]) + self._kd * (vd - v[:7])
        tau[7:] += self._finger_force(t)
        output.SetFromVector(tau)


def solve_ik(arm_plant, p_tcp, R_tcp, q_guess):
    ik = InverseKinematics(arm_plant)
    tcp = arm_plant.GetFrameByName("panda_tcp")
    ik.AddPositionConstraint(tcp, np.zeros(3), arm_plant.world_frame(),
                             p_tcp - 1e-5, p_tcp + 1e-5)
    ik.AddOrientationConstraint(arm_plant.world_frame(), R_tcp, tcp,
                                RotationMatrix(), 1e-4)
    q = ik.q()
    prog = ik.get_mutable_prog()
    prog.AddBoundingBoxConstraint(FINGER_OPEN, FINGER_OPEN, q[7:])
    prog.AddQuadraticErrorCost(np.eye(9), q_guess, q)
    prog.SetInitialGuess(q, q_guess)
    res = Solve(prog)
    assert res.is_success(), f"IK failed for {p_tcp}"
    return res.GetSolution(q)[:7]


def grasp_lift_plan(arm_plant, xy, R, z_pre, z_grasp, lift, times, squeeze):
    """Joint trajectory (descend, settle, close, lift, hold) by IK at the tool
    centre, and the finger force over time: open until T1, then squeeze."""
    T0, T1, T2, T3, T4 = times

    def smooth(s):
        return s * s * (3 - 2 * s)

    ts, qs = [], []
    q_prev = full_q(Q_HOME)
    for t, z in ([(0.0, z_pre)]
                 + [(T0 * s, z_pre + (z_grasp - z_pre) * smooth(s))
                    for s in np.linspace(0.1, 1.0, 10)]
                 + [(T1, z_grasp), (T2, z_grasp)]
                 + [(T2 + (T3 - T2) * s, z_grasp + lift * smooth(s))
                    for s in np.linspace(0.1, 1.0, 10)]
                 + [(T4, z_grasp + lift)]):
        qa = solve_ik(arm_plant, np.array([xy[0], xy[1], z]), R, q_prev)
        q_prev = full_q(qa)
        ts.append(t)
        qs.append(qa)
    q_traj = PiecewisePolynomial.CubicShapePreserving(
        ts, np.array(qs).T, zero_end_point_derivatives=True)

    def finger_force(t):
        if t < T1:
            return np.array([10.0, 10.0])          # hold open at the limit
        s = min(1.0, (t - T1) / 0.1)
        return -squeeze * s * np.ones(2)
    return q_traj, finger_force


def grasp_test(arm_plant, X_home, time_step, approx, squeeze, xy=None,
               verbose=True):
    R = X_home.rotation()
    xy = X_home.translation()[:2] if xy is None else np.asarray(xy, float)
    yaw = RollPitchYaw(R).yaw_angle()
    z_grasp, z_pre, lift = BLOCK_HALF, 0.13, 0.10

    # Timeline (s): [0, T0] descend z_pre -> z_grasp, [T0, T1] settle,
    # [T1, T2] close (force ramp 0.1 s, then constant), [T2, T3] lift,
    # [T3, T4] hold.
    T0, T1, T2, T3, T4 = 1.0, 1.3, 2.3, 3.3, 3.8

    q_traj, finger_force = grasp_lift_plan(arm_plant, xy, R, z_pre, z_grasp, lift,
                                           (T0, T1, T2, T3, T4), squeeze)

    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=time_step,
                             discrete_contact_approximation=approx,
                             contact_model="hydroelastic_with_fallback"),
        builder)
    panda, table, block, plate = add_models(plant)
    plant.Finalize()
    ctrl = builder.AddSystem(PandaPdController(arm_plant, q_traj,
                                               finger_force))
    builder.Connect(plant.get_state_output_port(panda), ctrl.get_input_port(0))
    builder.Connect(ctrl.get_output_port(0),
                    plant.get_actuation_input_port(panda))
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    plant.SetPositions(pctx, panda, full_q(q_traj.value(0.0).ravel()))
    block_body = plant.GetBodyByName("block", block)
    plant.SetFreeBodyPose(
        pctx, block_body,
        RigidTransform(RotationMatrix.MakeZRotation(yaw),
                       [xy[0], xy[1], BLOCK_HALF - 0.0002]))
    plate_body = plant.GetBodyByName("plate", plate)
    p_plate0 = np.array([0.55, 0.25, 0.0])
    plant.SetFreeBodyPose(pctx, plate_body, RigidTransform(p_plate0))
    tcp = plant.GetFrameByName("panda_tcp", panda)
    sim.Initialize()

    def snap():
        q = plant.GetPositions(pctx, panda)
        X_WB = block_body.EvalPoseInWorld(pctx)
        X_WT = tcp.CalcPoseInWorld(pctx)
        V = block_body.EvalSpatialVelocityInWorld(pctx)
        return dict(width=q[7] + q[8], q=q, bz=X_WB.translation()[2],
                    p_TB=X_WT.inverse() @ X_WB.translation(),
                    vb=np.linalg.norm(V.translational()),
                    tz=X_WT.translation()[2])

    sim.AdvanceTo(T1)
    s_before = snap()
    wall0 = time.perf_counter()
    sim.AdvanceTo(T2)
    s_closed = snap()
    sim.AdvanceTo(T3)
    s_lift = snap()
    # hold phase: sample jitter.
    vmax, widths, p_rel = 0.0, [], []
    t = T3
    while t < T4 - 1e-9:
        t = min(T4, t + 0.02)
        sim.AdvanceTo(t)
        s = snap()
        vmax = max(vmax, s["vb"])
        widths.append(s["width"])
        p_rel.append(s["p_TB"])
    wall = time.perf_counter() - wall0
    s_end = snap()
    p_rel = np.array(p_rel)
    slip_lift = np.linalg.norm(s_end["p_TB"] - s_closed["p_TB"])
    plate_drift = np.linalg.norm(
        plate_body.EvalPoseInWorld(pctx).translation() - p_plate0)
    ok = (s_end["bz"] > 0.08 and plate_drift < 1e-3 and slip_lift < 0.01
          and np.all(np.isfinite(s_end["q"])))
    if verbose:
        print(f"== grasp test (time_step {time_step}, {approx}, squeeze "
              f"{squeeze} N per finger) ==")
        print(f"  block xy = {np.round(xy, 4)}  yaw {yaw:+.4f}")
        print(f"  before close: width {s_before['width']:.4f} m, block z "
              f"{s_before['bz']:.4f}, tcp z {s_before['tz']:.4f}")
        print(f"  after close : width {s_closed['width']:.4f} m, block z "
              f"{s_closed['bz']:.4f}, block in tcp {np.round(s_closed['p_TB'], 4)}")
        print(f"  after lift  : width {s_lift['width']:.4f} m, block z "
              f"{s_lift['bz']:.4f}, tcp z {s_lift['tz']:.4f}")
        print(f"  end (+0.5 s): width {s_end['width']:.4f} m, block z "
              f"{s_end['bz']:.4f}, block in tcp {np.round(s_end['p_TB'], 4)}")
        print(f"  slip during lift+hold {slip_lift * 1000:.2f} mm; hold "
              f"phase (arm settling): max |v_block| {vmax:.4f} m/s, width std "
              f"{np.std(widths) * 1e6:.1f} um, block-in-tcp std "
              f"{np.max(np.std(p_rel, axis=0)) * 1e6:.1f} um")
        print(f"  plate resting on the table drifted {plate_drift * 1000:.3f} mm")
        print(f"  contact phase: {T4 - T1:.2f} sim s in {wall:.2f} wall s "
              f"-> {(T4 - T1) / wall:.2f}x real time")
        print(f"  RESULT: {'PASS' if ok else 'FAIL'}")
    return ok


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--time-step", type=float, nargs="+",
                    default=[0.002, 0.004])
    ap.add_argument("--approx", nargs="+", default=["lagged"],
                    help="discrete_contact_approximation(s): sap, lagged, "
                         "similar")
    ap.add_argument("--squeeze", type=float, default=30.0)
    ap.add_argument("--grasp-xy", type=float, nargs=2, default=None,
                    help="block position (default: home tcp xy)")
    ap.add_argument("--png", default="/tmp/check_models.png")
    ap.add_argument("--no-render", action="store_true")
    args = ap.parse_args()

    plant = MultibodyPlant(0.002)
    panda, *_ = add_models(plant)
    plant.Finalize()
    report_plant(plant, panda)
    arm_plant = make_arm_plant()
    X_home = report_home(arm_plant)
    if not args.no_render:
        render(args.png, [0.55, -0.12, BLOCK_HALF], [0.55, 0.15, 0.0])
    results = []
    for approx in args.approx:
        for dt in args.time_step:
            results.append(grasp_test(arm_plant, X_home, dt, approx,
                                      args.squeeze, args.grasp_xy))
    raise SystemExit(0 if all(results) else 1)


if __name__ == "__main__":
    main()
