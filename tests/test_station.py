import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from showharness_drake.station.ports import PortContractError, check_station_ports, expected_ports
from showharness_drake.station.sim_station import build_sim_station


def _scenario(**changes):
    """The default scenario with some fields replaced."""
    import dataclasses

    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    return dataclasses.replace(load_scenario(DEFAULT_SCENARIO), **changes)


def _red(image):
    """Where an RGB(A) image shows the red block."""
    return (image[:, :, 0] > 150) & (image[:, :, 1] < 80) & (image[:, :, 2] < 80)


@pytest.fixture(scope="module")
def station():
    return build_sim_station(_scenario())


def _hold_home(station, gripper_width, seconds):
    """Simulate the arm held at home with the gripper commanded to a width."""
    d = station.diagram
    ctx = d.CreateDefaultContext()
    station.set_arm_home(ctx, "franka")
    d.GetInputPort("franka.ee_pose_command").FixValue(
        ctx, d.GetOutputPort("franka.ee_pose_measured").Eval(ctx))
    d.GetInputPort("franka.gripper_command").FixValue(ctx, [gripper_width])
    Simulator(d, ctx).AdvanceTo(seconds)
    return d, ctx


def test_station_exposes_the_contract(station):
    check_station_ports(station.diagram, ["franka"], ["agentview", "wrist"], hardware=False)
    _, outputs = expected_ports(["franka"], ["agentview", "wrist"], privileged=False)
    assert "franka.ee_pose_measured" in outputs and "body_poses" not in outputs


def test_contract_rejects_privileged_ports_on_hardware(station):
    with pytest.raises(PortContractError, match="privileged"):
        check_station_ports(station.diagram, ["franka"], ["agentview", "wrist"], hardware=True)
    with pytest.raises(PortContractError, match="missing"):
        check_station_ports(station.diagram, ["left", "right"], ["agentview"], hardware=False)


def test_cameras_render_the_scene(station):
    ctx = station.diagram.CreateDefaultContext()
    station.set_arm_home(ctx, "franka")
    agent = station.diagram.GetOutputPort("agentview.rgb_image").Eval(ctx).data[:, :, :3]
    wrist = station.diagram.GetOutputPort("wrist.rgb_image").Eval(ctx).data[:, :, :3]
    assert agent.shape == (256, 256, 3) and wrist.shape == (256, 256, 3)
    assert _red(agent).sum() > 10, "the red block is visible from the agent view"
    assert agent.std() > 20 and wrist.std() > 20


def test_controller_holds_and_tracks_a_setpoint(station):
    from pydrake.math import RigidTransform
    d = station.diagram
    ctx = d.CreateDefaultContext()
    station.set_arm_home(ctx, "franka")
    X0 = d.GetOutputPort("franka.ee_pose_measured").Eval(ctx)
    target = RigidTransform(X0.rotation(), X0.translation() + [0.0, 0.03, -0.02])
    d.GetInputPort("franka.ee_pose_command").FixValue(ctx, target)
    d.GetInputPort("franka.gripper_command").FixValue(ctx, [0.02])
    Simulator(d, ctx).AdvanceTo(1.0)
    X = d.GetOutputPort("franka.ee_pose_measured").Eval(ctx)
    assert np.linalg.norm(X.translation() - target.translation()) < 1e-3
    assert d.GetOutputPort("franka.gripper_width_measured").Eval(ctx)[0] == pytest.approx(0.02, abs=2e-3)
    assert d.GetOutputPort("franka.joint_state_measured").Eval(ctx).shape == (14,)
    assert np.all(np.isfinite(d.GetOutputPort("franka.wrench_estimated").Eval(ctx)))


def test_controllers_convert_to_autodiff_for_linearization(station):
    from pydrake.autodiffutils import AutoDiffXd, InitializeAutoDiff
    controller = station.diagram.GetSubsystemByName("franka.cartesian_impedance")
    ad = controller.ToAutoDiffXd()
    ctx = ad.CreateDefaultContext()
    q = np.array([0.0, -0.55, 0.0, -2.25, 0.0, 1.7, 0.785])
    x = np.concatenate([q, np.zeros(7)])
    ad.get_input_port(0).FixValue(ctx, InitializeAutoDiff(x).flatten())
    plant = station.arms["franka"].control_plant
    pc = plant.CreateDefaultContext()
    plant.SetPositions(pc, q)
    X = plant.GetFrameByName("panda_tcp").CalcPoseInWorld(pc)
    pose = np.concatenate([X.rotation().ToQuaternion().wxyz(), X.translation()])
    ad.get_input_port(1).FixValue(ctx, np.array([AutoDiffXd(v) for v in pose]))
    tau = ad.get_output_port(0).Eval(ctx)
    from pydrake.autodiffutils import ExtractGradient, ExtractValue
    D = ExtractGradient(tau)
    assert D.shape == (7, 14) and np.all(np.isfinite(D))
    # At the setpoint the torque is gravity compensation, and it stiffens against motion.
    assert np.all(np.diag(D[:, :7]) < 0)


def test_gripper_is_a_force_limited_servo_on_coupled_fingers(station):
    cfg = station.scenario.arms[0].gripper
    plant = station.plant
    fingers = [plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices()
               if plant.get_joint_actuator(i).joint().name() in station.arms["franka"].config.finger_joints]
    assert len(fingers) == 2
    for actuator in fingers:
        assert actuator.has_controller() and actuator.effort_limit() == cfg.force_limit
    assert plant.num_constraints() == 1  # the finger coupler
    # Closing on nothing: the fingers meet symmetrically and the width reaches zero.
    d, ctx = _hold_home(station, gripper_width=0.0, seconds=0.5)
    q = plant.GetPositions(station.plant_context(ctx))[station.arms["franka"].finger_q_indices]
    assert q[0] == pytest.approx(q[1], abs=1e-6)
    assert d.GetOutputPort("franka.gripper_width_measured").Eval(ctx)[0] == pytest.approx(0.0, abs=1e-3)


def test_cameras_have_their_own_scene_graph_that_follows_the_plant(station):
    from showharness_drake.station.sim_station import RENDERER_NAME
    # The plant's scene graph, updated every step for contact, moves no visuals.
    assert not station.scene_graph.HasRenderer(RENDERER_NAME)
    assert station.render_scene_graph.HasRenderer(RENDERER_NAME)
    d = station.diagram
    ctx = d.CreateDefaultContext()
    station.set_arm_home(ctx, "franka")
    wrist = d.GetOutputPort("wrist.rgb_image")
    before = wrist.Eval(ctx).data.copy()
    pc = station.plant_context(ctx)
    q = station.plant.GetPositions(pc)
    q[station.arms["franka"].arm_q_indices[0]] += 0.4  # swing the base joint
    station.plant.SetPositions(pc, q)
    assert np.abs(wrist.Eval(ctx).data.astype(int) - before).mean() > 5, \
        "the wrist camera moves with the hand"


def _block_height_after(station, seconds):
    d, ctx = _hold_home(station, gripper_width=0.08, seconds=seconds)
    poses = d.GetOutputPort("body_poses").Eval(ctx)
    return poses[station.body_indices()["block::block"]].translation()[2]


def test_the_table_top_is_a_half_space_on_the_world(station):
    from pydrake.geometry import HalfSpace, Role
    inspector = station.scene_graph.model_inspector()
    world = inspector.world_frame_id()
    planes = [g for g in inspector.GetAllGeometryIds(Role.kProximity)
              if isinstance(inspector.GetShape(g), HalfSpace)]
    assert [inspector.GetName(g) for g in planes] == ["support_surface"]
    assert inspector.GetFrameId(planes[0]) == world
    # The block rests on it (its centre 2 cm up) ...
    assert _block_height_after(station, 0.5) == pytest.approx(0.02, abs=1e-3)
    # ... and without it nothing holds the block up: the table model draws only.
    fall = _block_height_after(build_sim_station(_scenario(support_surface=None)), 0.5)
    assert fall < -0.5
    # Drake warns, at a process's first context with a rigid half-space, that
    # deformables would ignore it (there are none): filtered out, and only it.
    _, err = _python(QUIET_HALF_SPACE, {})
    assert "half spaces" not in err and "drake_log_check" in err


QUIET_HALF_SPACE = """
import logging
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.scenario import load_scenario
from showharness_drake.station.sim_station import build_sim_station
build_sim_station(load_scenario(DEFAULT_SCENARIO)).diagram.CreateDefaultContext()
logging.getLogger("drake").warning("drake_log_check")  # the rest still gets through
"""


def test_stations_share_the_arms_control_plant():
    a, b = build_sim_station(_scenario()), build_sim_station(_scenario(renderer="vtk"))
    assert a.arms["franka"].control_plant is b.arms["franka"].control_plant


def _python(script: str, env_changes: dict, *args: str, timeout: float = 120):
    """Run `script` in a fresh interpreter: which engines a process can make
    depends on what it made before (see station/renderers.py). Returns
    (stdout, stderr)."""
    import os
    import subprocess
    import sys
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env.update(env_changes)
    run = subprocess.run([sys.executable, "-c", script, *args], capture_output=True,
                         text=True, env=env, timeout=timeout)
    assert run.returncode == 0, run.stderr[-2000:]
    return run.stdout, run.stderr


RENDERER_CHOICE = """
import dataclasses, sys
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.scenario import load_scenario
from showharness_drake.station.parsing import StationBuildError
from showharness_drake.station.sim_station import build_sim_station
for spec in sys.argv[1:]:
    renderer, _, backend = spec.partition(":")
    scenario = load_scenario(DEFAULT_SCENARIO)
    scenario.render_engine.backend = backend
    try:
        station = build_sim_station(dataclasses.replace(scenario, renderer=renderer))
    except StationBuildError as e:
        print(e)
        continue
    image = station.diagram.GetOutputPort("agentview.rgb_image").Eval(
        station.diagram.CreateDefaultContext()).data
    red = (image[:, :, 0] > 150) & (image[:, :, 1] < 80) & (image[:, :, 2] < 80)
    print(station.renderer, int(red.sum()))
"""


def test_renderer_choice_without_a_display():
    # $DISPLAY names a display that does not answer: no GL, and no private Xvfb.
    out, _ = _python(RENDERER_CHOICE, {"DISPLAY": ":987"}, "gl", "auto", "gl")
    refused, auto, after_egl = out.splitlines()
    assert refused.startswith("scenario.renderer: renderer 'gl' could not open X display :987")
    assert "Unset DISPLAY" in refused
    engine, red = auto.split()
    assert engine == "vtk" and int(red) > 10, "VTK through EGL draws the red block"
    # GLX after EGL would end the process inside Xlib: refused with a reason instead.
    assert "already drew through EGL" in after_egl
    # No DISPLAY and no Xvfb on the PATH: gl says so, auto falls back to VTK.
    out, _ = _python(RENDERER_CHOICE, {"PATH": "/nonexistent"}, "vtk:GLX", "gl", "auto")
    glx, gl, auto = out.splitlines()
    assert glx == ("scenario.renderer: render_engine.backend 'GLX' needs an X display: "
                   "no DISPLAY is set and Xvfb is not installed (apt-get install xvfb)")
    assert gl.startswith("scenario.renderer: renderer 'gl' needs an X display: no DISPLAY")
    assert auto.split()[0] == "vtk"


GL_AND_VTK = """
import dataclasses, json, os, sys
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.scenario import load_scenario
from showharness_drake.station.sim_station import build_sim_station
out = {}
for renderer in ("auto", "vtk", "gl"):
    station = build_sim_station(dataclasses.replace(load_scenario(DEFAULT_SCENARIO),
                                                    renderer=renderer))
    ctx = station.diagram.CreateDefaultContext()
    station.set_arm_home(ctx, "franka")
    image = station.diagram.GetOutputPort("agentview.rgb_image").Eval(ctx).data[:, :, :3]
    out[renderer] = {"engine": station.renderer, "pixels": image.tolist()}
out["display"] = os.environ.get("DISPLAY")
json.dump(out, sys.stdout)
"""


def test_a_private_xvfb_gives_gl_and_vtk_the_same_scene():
    import json
    import os
    import shutil
    import time
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb): the GL renderer needs X")
    out = json.loads(_python(GL_AND_VTK, {})[0])
    # No DISPLAY: `auto` started an Xvfb for the process and drew with GL;
    # after GL, VTK draws through GLX on the same display.
    assert [out[k]["engine"] for k in ("auto", "vtk", "gl")] == ["gl", "vtk", "gl"]
    socket = f"/tmp/.X11-unix/X{out['display'].lstrip(':')}"
    deadline = time.monotonic() + 10
    while os.path.exists(socket) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not os.path.exists(socket), "the private Xvfb ends with its process"
    images = {k: np.array(out[k]["pixels"], dtype=int) for k in ("gl", "vtk")}
    red = {k: _red(v) for k, v in images.items()}
    assert red["gl"].sum() > 10
    # The block lands on the same pixels, and the images differ only in
    # shading and edges (a moved camera or object would be far larger).
    assert (red["gl"] & red["vtk"]).sum() >= 0.7 * red["vtk"].sum()
    assert np.abs(images["gl"] - images["vtk"]).mean() < 2  # 0.5 measured; 3.7 at 3 px off
