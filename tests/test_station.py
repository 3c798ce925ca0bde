import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from showharness_drake.station.ports import PortContractError, check_station_ports, expected_ports
from showharness_drake.station.sim_station import build_sim_station


@pytest.fixture(scope="module")
def station():
    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    return build_sim_station(load_scenario(DEFAULT_SCENARIO))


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
    red = (agent[:, :, 0] > 150) & (agent[:, :, 1] < 80) & (agent[:, :, 2] < 80)
    assert red.sum() > 10, "the red block is visible from the agent view"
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
    gripper = station.diagram.GetSubsystemByName("franka.gripper_controller").ToAutoDiffXd()
    assert gripper.num_output_ports() == 1
