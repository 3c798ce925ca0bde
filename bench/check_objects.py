#!/usr/bin/env python3
"""Figures for the pick-and-place objects in models/objects/ (banana,
tennis_ball, teddy_bear, chess_piece, bowl). Prints a report; asserts nothing.

    .venv/bin/python bench/check_objects.py [--png /tmp/check_objects.png]
        [--objects banana bowl ...] [--no-render] [--repeats 3]

1. per object: mass, CoM, compliant tetrahedra per collision geometry;
2. drop test: discrete plant (time_step 0.004, hydroelastic_with_fallback,
   lagged) with the table welded (top at z = 0); the object's model frame
   starts 1 cm above the table; after 2 s: pose, linear / angular speed,
   hydroelastic contact surfaces, and wall-clock ms per step over the resting
   second t in [1, 2] s, against the table alone;
3. bowl: the 4 cm block (and the other objects) released above the bowl's
   centre with its bottom 3 cm above the rim: where it rests after 2 s;
4. tennis ball: launched rolling at 0.3 m/s: distance and speed;
5. grasp: the Panda descends to each object's "grasp" frame, squeezes with
   --squeeze N per finger, lifts 10 cm: rise, slip, ms per step;
6. renders all five side by side (RenderEngineVtk, 320x240) from about
   (1.3, 0, 0.7) looking at (0.5, 0, 0.05) to --png, and the same scene from
   the scenario's 256x256 agent-view camera to --agentview-png.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera,
    RenderCameraCore, Role,
)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from showharness_drake.scenario import SupportSurface
from showharness_drake.station.sim_station import add_support_surface

sys.path.insert(0, str(Path(__file__).resolve().parent))
from check_models import (  # noqa: E402  (a sibling bench script)
    FINGER_OPEN, Q_HOME, PandaPdController, add_lit_renderer, full_q, grasp_lift_plan, look_at,
    make_arm_plant)

REPO = Path(__file__).resolve().parents[1]
PKG_XML = REPO / "models" / "package.xml"
URL = "package://showharness_models/objects/{}.sdf"
PANDA_URL = "package://showharness_models/franka/panda_arm_hand.sdf"
OBJECTS = ["banana", "tennis_ball", "teddy_bear", "chess_piece", "bowl"]
TIME_STEP = 0.004
BOWL_RIM, BOWL_R_IN, BOWL_FLOOR = 0.050, 0.070, 0.009
BLOCK_HALF = 0.02
# lowest point of each object relative to its model frame when dropped into
# the bowl (all frames are at the lowest point, the block's is its centre)
BOTTOM_OFFSET = {"block": BLOCK_HALF}
START_Z = {"block": BLOCK_HALF}        # the block's frame is at its centre


def build(names, time_step=TIME_STEP, renderer=False, panda=False):
    """Plant + scene graph with the table welded (top at z = 0) and one
    instance of each name in `names` (and the Panda, base welded at the
    origin, when `panda`). Returns (builder, plant, sg, bodies)."""
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=time_step,
                             contact_model="hydroelastic_with_fallback",
                             discrete_contact_approximation="lagged"),
        builder)
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(PKG_XML))
    table = parser.AddModelsFromUrl(URL.format("table"))[0]
    plant.WeldFrames(plant.world_frame(),
                     plant.GetFrameByName("table_top", table))
    add_support_surface(plant, SupportSurface())  # the table model only draws
    if panda:
        model = parser.AddModelsFromUrl(PANDA_URL)[0]
        plant.WeldFrames(plant.world_frame(),
                         plant.GetFrameByName("panda_link0", model))
    bodies = []
    for name in names:
        model = parser.AddModelsFromUrl(URL.format(name))[0]
        bodies.append(plant.GetBodyByName(name, model))
    plant.Finalize()
    if renderer:
        add_lit_renderer(sg)
    return builder, plant, sg, bodies


def speeds(body, pctx):
    V = body.EvalSpatialVelocityInWorld(pctx)
    return np.linalg.norm(V.translational()), np.linalg.norm(V.rotational())


def fmt_pose(X):
    rpy = np.degrees(RollPitchYaw(X.rotation()).vector())
    return (f"xyz ({X.translation()[0]:+.4f}, {X.translation()[1]:+.4f}, "
            f"{X.translation()[2]:+.4f}) rpy ({rpy[0]:+6.1f}, {rpy[1]:+6.1f},"
            f" {rpy[2]:+6.1f}) deg")


def contact_summary(plant, pctx):
    cr = plant.get_contact_results_output_port().Eval(pctx)
    faces = [cr.hydroelastic_contact_info(i).contact_surface().num_faces()
             for i in range(cr.num_hydroelastic_contacts())]
    return (f"{cr.num_hydroelastic_contacts()} hydroelastic surfaces "
            f"({sum(faces)} faces), {cr.num_point_pair_contacts()} point "
            f"pairs")


def timed_steps(sim, t0, t1):
    """(wall, process CPU) ms per plant step advancing from t0 to t1. CPU
    time is the steadier figure when other work shares the machine."""
    steps = round((t1 - t0) / TIME_STEP)
    w0, c0 = time.perf_counter(), time.process_time()
    sim.AdvanceTo(t1)
    return np.array([time.perf_counter() - w0,
                     time.process_time() - c0]) * 1e3 / steps


# ---------------------------------------------------------------------------
def describe(name):
    _, plant, sg, (body,) = build([name])
    insp = sg.model_inspector()
    tets = []
    for gid in plant.GetCollisionGeometriesForBody(body):
        mesh = insp.maybe_get_hydroelastic_mesh(gid)
        n = mesh.num_elements() if hasattr(mesh, "num_elements") else 0
        tets.append((insp.GetName(gid).split("::")[-1], n))
    n_vis = len(insp.GetGeometries(plant.GetBodyFrameIdOrThrow(body.index()),
                                   Role.kIllustration))
    M = body.default_spatial_inertia()
    I = M.CalcRotationalInertia().CopyToFullMatrix3()
    I_com = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
    print(f"  {name}: mass {body.default_mass() * 1000:.1f} g, CoM "
          f"{np.round(M.get_com(), 4)}, principal moments about CoM "
          + " ".join(f"{m:.2e}" for m in np.linalg.eigvalsh(I_com))
          + " kg m^2 "
          f"(valid {M.IsPhysicallyValid() and np.all(np.linalg.eigvalsh(I) > 0)})")
    print(f"    {n_vis} visuals, {len(tets)} collision geometries, "
          f"{sum(n for _, n in tets)} tets: "
          + ", ".join(f"{g.replace('_collision', '')} {n}" for g, n in tets))


def baseline_cost(repeats):
    builder, plant, _, _ = build([])
    sim = Simulator(builder.Build())
    sim.Initialize()
    sim.AdvanceTo(1.0)
    return np.min([timed_steps(sim, 1.0 + k, 2.0 + k)
                   for k in range(repeats)], axis=0)


def drop_test(name, repeats, yaw=0.3):
    builder, plant, _, (body,) = build([name])
    sim = Simulator(builder.Build())
    ctx = sim.get_mutable_context()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    X0 = RigidTransform(RotationMatrix.MakeZRotation(yaw),
                        [0.5, 0.0, START_Z.get(name, 0.0) + 0.01])
    plant.SetFreeBodyPose(pctx, body, X0)
    sim.Initialize()
    start = time.perf_counter()
    sim.AdvanceTo(1.0)
    settle_ms = (time.perf_counter() - start) * 1e3 / round(1.0 / TIME_STEP)
    v1 = speeds(body, pctx)
    rest_ms = timed_steps(sim, 1.0, 2.0)
    X = body.EvalPoseInWorld(pctx)
    v, w = speeds(body, pctx)
    summary = contact_summary(plant, pctx)
    # extra resting seconds for a steadier timing figure
    more = [timed_steps(sim, 2.0 + k, 3.0 + k) for k in range(repeats - 1)]
    X3 = body.EvalPoseInWorld(pctx)
    drift = np.linalg.norm(X3.translation() - X.translation())
    # chatter check: every step for 0.5 s more (untimed)
    t, vmax, wmax = sim.get_context().get_time(), 0.0, 0.0
    for k in range(125):
        sim.AdvanceTo(t + TIME_STEP * (k + 1))
        vk, wk = speeds(body, pctx)
        vmax, wmax = max(vmax, vk), max(wmax, wk)
    return dict(X=X, v=v, w=w, v1=v1[0], settle_ms=settle_ms,
                rest_ms=np.min([rest_ms] + more, axis=0), summary=summary,
                dz=X.translation()[2] - START_Z.get(name, 0.0), drift=drift,
                vmax=vmax, wmax=wmax,
                t_end=sim.get_context().get_time())


def bowl_drop(obj, yaw=0.4):
    builder, plant, _, (bowl, body) = build(["bowl", obj])
    sim = Simulator(builder.Build())
    pctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    p_bowl = np.array([0.5, 0.0, 0.0])
    plant.SetFreeBodyPose(pctx, bowl, RigidTransform(p_bowl))
    z0 = BOWL_RIM + 0.03 + BOTTOM_OFFSET.get(obj, 0.0)
    plant.SetFreeBodyPose(pctx, body, RigidTransform(
        RotationMatrix.MakeZRotation(yaw), p_bowl + [0, 0, z0]))
    sim.Initialize()
    vmax_late = vbowl = 0.0
    for t in np.arange(TIME_STEP, 2.0 + 1e-9, TIME_STEP):
        sim.AdvanceTo(t)
        if t > 1.5:
            vmax_late = max(vmax_late, speeds(body, pctx)[0])
            vbowl = max(vbowl, speeds(bowl, pctx)[0])
    X_WB = body.EvalPoseInWorld(pctx)
    X_WBowl = bowl.EvalPoseInWorld(pctx)
    p = X_WBowl.inverse() @ X_WB.translation()
    # radial distance of the CoM (the tennis ball's frame is on its surface)
    p_com = X_WBowl.inverse() @ (X_WB @ body.default_com())
    bottom = p[2] - BOTTOM_OFFSET.get(obj, 0.0)
    v, _ = speeds(body, pctx)
    bowl_shift = np.linalg.norm(X_WBowl.translation()[:2] - p_bowl[:2])
    bowl_sink = X_WBowl.translation()[2] - p_bowl[2]
    # inside: CoM within the wall and lower than if it stood on the rim
    com_rest = body.default_com()[2] + BOTTOM_OFFSET.get(obj, 0.0)
    inside = (np.hypot(p_com[0], p_com[1]) < BOWL_R_IN
              and p_com[2] < BOWL_RIM + com_rest)
    print(f"  {obj:12s} CoM at r = {np.hypot(p_com[0], p_com[1]) * 1000:5.1f} "
          f"mm from the bowl axis (wall at {BOWL_R_IN * 1000:.0f} mm), frame z "
          f"{p[2] * 1000:5.1f} mm in the bowl (floor top at "
          f"{BOWL_FLOOR * 1000:.0f} mm"
          + (f", block bottom at {bottom * 1000:.1f} mm" if obj == "block"
             else "") + f"); |v| {v * 1000:.3f} mm/s, max |v| over the "
          f"steps in [1.5, 2] s {vmax_late * 1000:.2f} mm/s; bowl slid "
          f"{bowl_shift * 1000:.2f} mm, frame z {bowl_sink * 1000:+.2f} mm, "
          f"max |v| {vbowl * 1000:.2f} mm/s; "
          f"{'INSIDE' if inside else 'NOT inside'}")


def roll_test(speed=0.3):
    from pydrake.multibody.math import SpatialVelocity
    builder, plant, _, (body,) = build(["tennis_ball"])
    sim = Simulator(builder.Build())
    pctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    center = plant.GetFrameByName("center")
    plant.SetFreeBodyPose(pctx, body, RigidTransform([0.2, 0.0, 0.0]))
    sim.Initialize()
    sim.AdvanceTo(0.5)                       # settle
    # rolling without slip along +x: the centre moves at `speed`; the link
    # origin (on the surface) gets v_Bo = v_C + w x (p_Bo - p_C).
    p_C = center.CalcPoseInWorld(pctx).translation()
    p_Bo = body.EvalPoseInWorld(pctx).translation()
    w = np.array([0.0, speed / 0.0325, 0.0])
    v_Bo = np.array([speed, 0, 0]) + np.cross(w, p_Bo - p_C)
    plant.SetFreeBodySpatialVelocity(pctx, body, SpatialVelocity(w=w, v=v_Bo))
    out = []
    for t in (1.0, 1.5, 2.5, 4.5):
        sim.AdvanceTo(t)
        p = center.CalcPoseInWorld(pctx).translation()
        v = center.CalcSpatialVelocityInWorld(pctx).translational()
        out.append((t - 0.5, p[0] - p_C[0], np.linalg.norm(v)))
    print(f"  tennis_ball launched rolling at {speed} m/s (centre): "
          + "; ".join(f"after {t:.1f} s {d * 100:.1f} cm, {v:.3f} m/s"
                      for t, d, v in out))


# ---------------------------------------------------------------------------
# grasp test: the Panda (joint PD + gravity compensation along IK waypoints,
# as in bench/check_models.py) descends to the object's "grasp" frame, squeezes
# with a constant force per finger, lifts 10 cm and holds.
# closing axis of each object, in its own frame (None: any)
CLOSE_AXIS = {"banana": "x", "teddy_bear": "y", "bowl": "x", "block": "x",
              "tennis_ball": None, "chess_piece": None}


def grasp_test(name, squeeze=30.0):

    arm_plant = make_arm_plant()
    actx = arm_plant.CreateDefaultContext()
    arm_plant.SetPositions(actx, full_q(Q_HOME))
    X_home = arm_plant.GetFrameByName("panda_tcp").CalcPoseInWorld(actx)
    R = X_home.rotation()
    hand_y = R.matrix()[:, 1]
    yaw_y = np.arctan2(hand_y[1], hand_y[0])
    axis = CLOSE_AXIS[name]
    yaw = {"x": yaw_y, "y": yaw_y - np.pi / 2, None: 0.0}[axis]
    xy = X_home.translation()[:2]

    builder, plant, _, (body,) = build([name], panda=True)
    if name == "block":     # reference: frame at the centre, no grasp frame
        p_OG, z_obj = np.zeros(3), BLOCK_HALF
    else:
        grasp = plant.GetFrameByName("grasp", body.model_instance())
        p_OG, z_obj = grasp.GetFixedPoseInBodyFrame().translation(), 0.0
    R_WO = RotationMatrix.MakeZRotation(yaw)
    p_WO = np.array([xy[0], xy[1], z_obj]) - R_WO @ np.array(
        [p_OG[0], p_OG[1], 0.0])
    z_grasp, z_pre, lift = p_OG[2] + z_obj, 0.16, 0.10
    T0, T1, T2, T3, T4 = 1.0, 1.3, 2.3, 3.3, 3.8

    q_traj, finger_force = grasp_lift_plan(arm_plant, xy, R, z_pre, z_grasp, lift,
                                           (T0, T1, T2, T3, T4), squeeze)

    panda = plant.GetModelInstanceByName("panda")
    ctrl = builder.AddSystem(PandaPdController(arm_plant, q_traj,
                                               finger_force))
    builder.Connect(plant.get_state_output_port(panda), ctrl.get_input_port(0))
    builder.Connect(ctrl.get_output_port(0),
                    plant.get_actuation_input_port(panda))
    sim = Simulator(builder.Build())
    pctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    plant.SetPositions(pctx, panda, full_q(q_traj.value(0.0).ravel(), FINGER_OPEN))
    plant.SetFreeBodyPose(pctx, body, RigidTransform(R_WO, p_WO))
    tcp = plant.GetFrameByName("panda_tcp", panda)
    sim.Initialize()

    def snap():
        q = plant.GetPositions(pctx, panda)
        X_WB = body.EvalPoseInWorld(pctx)
        X_WT = tcp.CalcPoseInWorld(pctx)
        return dict(width=q[7] + q[8], z=X_WB.translation()[2],
                    p_TB=X_WT.inverse() @ X_WB.translation(),
                    tilt=np.degrees(RollPitchYaw(
                        X_WT.rotation().inverse() @ X_WB.rotation())
                        .vector()))

    sim.AdvanceTo(T1)
    s0 = snap()
    w0, c0 = time.perf_counter(), time.process_time()
    sim.AdvanceTo(T2)
    s1 = snap()
    sim.AdvanceTo(T4)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    s2 = snap()
    rise = s2["z"] - s0["z"]
    slip = np.linalg.norm(s2["p_TB"] - s1["p_TB"])
    dtilt = np.max(np.abs((s2["tilt"] - s1["tilt"] + 180) % 360 - 180))
    steps = round((T4 - T1) / TIME_STEP)
    print(f"  {name:12s} TCP z {z_grasp:.4f}: width closed {s1['width'] * 1000:5.1f}"
          f" mm, object rose {rise * 1000:6.1f} mm of {lift * 1000:.0f}, slip "
          f"{slip * 1000:5.2f} mm, turned {dtilt:5.1f} deg in the hand; "
          f"contact phase {wall * 1e3 / steps:.3f} ms/step wall "
          f"({cpu * 1e3 / steps:.3f} CPU) -> "
          f"{'HELD' if rise > 0.09 and slip < 0.01 else 'NOT held'}")


# ---------------------------------------------------------------------------
LAYOUT = {  # name: (x, y, yaw) on the table, left to right in the image
    "bowl": (0.50, -0.30, 0.0),
    "chess_piece": (0.52, -0.15, 0.0),
    "teddy_bear": (0.52, -0.04, 0.0),
    "tennis_ball": (0.50, 0.07, 0.0),
    "banana": (0.50, 0.24, np.pi),
}


def render(png, size, eye, target, fov_y_deg, settle=True):
    names = list(LAYOUT)
    builder, plant, sg, bodies = build(names, renderer=True)
    info = CameraInfo(width=size[0], height=size[1],
                      fov_y=np.radians(fov_y_deg))
    core = RenderCameraCore("vtk", info, ClippingRange(0.05, 10.0),
                            RigidTransform())
    sensor = builder.AddSystem(RgbdSensor(
        parent_id=sg.world_frame_id(), X_PB=look_at(eye, target),
        color_camera=ColorRenderCamera(core, False),
        depth_camera=DepthRenderCamera(core, DepthRange(0.05, 10.0))))
    builder.Connect(sg.get_query_output_port(),
                    sensor.query_object_input_port())
    sim = Simulator(builder.Build())
    ctx = sim.get_mutable_context()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    for name, body in zip(names, bodies):
        x, y, yaw = LAYOUT[name]
        plant.SetFreeBodyPose(pctx, body, RigidTransform(
            RotationMatrix.MakeZRotation(yaw), [x, y, 0.001]))
    if settle:
        sim.AdvanceTo(0.5)
    img = sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(ctx))
    from PIL import Image
    Image.fromarray(np.array(img.data, copy=True)[:, :, :3]).save(png)
    print(f"  wrote {png} ({size[0]}x{size[1]}, eye {eye}, target {target}, "
          f"fov_y {fov_y_deg} deg)")


# ---------------------------------------------------------------------------
def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", nargs="+", default=OBJECTS)
    ap.add_argument("--png", default="/tmp/check_objects.png")
    ap.add_argument("--agentview-png", default="/tmp/check_objects_agentview.png")
    ap.add_argument("--no-render", action="store_true")
    ap.add_argument("--no-grasp", action="store_true")
    ap.add_argument("--squeeze", type=float, default=30.0,
                    help="grasp force per finger (N)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="resting seconds timed per object (best is shown)")
    ap.add_argument("--no-references", dest="references",
                    action="store_false",
                    help="skip the block and plate reference rows")
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, "
          f"{__import__('os').cpu_count()} cores, Python "
          f"{platform.python_version()}, time_step {TIME_STEP}, lagged, "
          f"hydroelastic_with_fallback")

    print("\n== models ==")
    for name in args.objects:
        describe(name)

    print("\n== drop from 1 cm onto the table, report at t = 2 s ==")
    print("  ms/step: wall clock (and process CPU) per 4 ms plant step while "
          f"resting, best of {args.repeats} one-second windows; extra = "
          "minus the table alone")
    base = baseline_cost(args.repeats)
    print(f"  table alone: {base[0]:.4f} ({base[1]:.4f}) ms/step")
    print(f"  {'object':12s} {'|v| mm/s':>9s} {'|w| rad/s':>9s} {'dz mm':>6s} "
          f"{'drift mm':>8s} {'rest ms/step':>16s} {'extra ms/step':>16s}")
    refs = ["block", "plate"] if args.references else []
    for name in args.objects + refs:
        r = drop_test(name, args.repeats)
        ref = "  (reference)" if name in refs else ""
        print(f"  {name:12s} {r['v'] * 1000:9.4f} {r['w']:9.4f} "
              f"{r['dz'] * 1000:6.2f} {r['drift'] * 1000:8.3f} "
              f"{r['rest_ms'][0]:7.4f} ({r['rest_ms'][1]:.4f}) "
              f"{r['rest_ms'][0] - base[0]:+7.4f} "
              f"({r['rest_ms'][1] - base[1]:+.4f}){ref}")
        print(f"    pose {fmt_pose(r['X'])}; {r['summary']}; first second "
              f"(falling + settling) {r['settle_ms']:.4f} ms/step; chatter "
              f"check, every step for 0.5 s: max |v| "
              f"{r['vmax'] * 1000:.4f} mm/s, max |w| {r['wmax']:.5f} rad/s")
    print("  dz: the model frame's height at rest (it starts at 1 cm); drift: "
          "how far it moved while being timed after t = 2 s")

    if "bowl" in args.objects:
        print("\n== released above the bowl centre, bottom 3 cm above the "
              "rim; at t = 2 s ==")
        for obj in ["block"] + [o for o in args.objects if o != "bowl"]:
            bowl_drop(obj)
    if "tennis_ball" in args.objects:
        print("\n== tennis ball rolling ==")
        roll_test()

    if not args.no_grasp:
        print(f"\n== grasp with the Panda: descend to the object's grasp "
              f"frame, squeeze {args.squeeze} N per finger, lift 10 cm ==")
        for name in args.objects + (["block"] if args.references else []):
            grasp_test(name, args.squeeze)

    if not args.no_render:
        print("\n== render ==")
        render(args.png, (320, 240), (1.3, 0.0, 0.7), (0.5, 0.0, 0.05), 40.0)
        render(args.agentview_png, (256, 256), (1.35, 0.0, 0.85),
               (0.40, 0.0, 0.22), 55.0)


if __name__ == "__main__":
    main()
