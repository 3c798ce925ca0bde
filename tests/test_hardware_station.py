"""HardwareStation's wiring, with drivers that record what they are told: which
commands reach a driver (only changes), what the measured ports publish (the
latched reading), what a refusal and a fault do. The drivers against real
peers are tested in test_hardware_franka.py (and the Piper's and cameras' files)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from franky_sim_helpers import FRANKY_SIM_SCENARIO
from showharness_drake.scenario import load_scenario
from showharness_drake.station import ports
from showharness_drake.station.hardware.drivers import (
    ArmDriver, ArmState, CameraDriver, DriverFault, FeedbackWatch, SetpointRefused)
from showharness_drake.station.hardware.station import HardwareStation


class RecordingArm(ArmDriver):
    """Reports a fixed state; records commands; refuses poses above z_max."""

    kind = "recording"

    def __init__(self, X: RigidTransform, z_max: float = 1.0):
        self.X, self.z_max = X, z_max
        self.poses, self.widths, self.holds = [], [], 0
        self.fail = None

    def connect(self): ...
    def enable(self): ...
    def close(self): ...
    def versions(self): return {"fake": "1"}

    def read(self) -> ArmState:
        if self.fail:
            raise DriverFault("arm", self.fail)
        return ArmState(1.0, np.arange(7.0), np.zeros(7), self.X, 0.08, np.arange(6.0))

    def command_pose(self, X):
        if X.translation()[2] > self.z_max:
            raise SetpointRefused("arm", "too high")
        self.poses.append(X.translation().copy())

    def command_gripper(self, width):
        self.widths.append(width)

    def hold(self):
        self.holds += 1


class FlatCamera(CameraDriver):
    kind = "flat"

    def __init__(self, camera):
        self.frame = np.full((camera.height, camera.width, 3), 77, np.uint8)

    def start(self): ...
    def close(self): ...
    def versions(self): return {}
    def latest(self, wait=True): return self.frame


def _harness(pose_command: RigidTransform, width: float, z_max: float = 1.0):
    scenario = load_scenario(FRANKY_SIM_SCENARIO)
    X0 = RigidTransform([0.5, 0.0, 0.4])
    arm = RecordingArm(X0, z_max)
    station = HardwareStation(scenario, {"franka": arm},
                              {c.name: FlatCamera(c) for c in scenario.cameras}, publish_period=0.01)
    builder = DiagramBuilder()
    builder.AddSystem(station)
    for signal in ("ee_pose_command", "gripper_command"):
        builder.ExportInput(station.GetInputPort(f"franka.{signal}"), signal)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    _command(diagram, context, pose_command, width)
    station.latch(context)
    return station, arm, diagram, context


def _command(diagram, context, X: RigidTransform, width: float) -> None:
    """What the interpreter would output: a tool setpoint and a finger width."""
    diagram.GetInputPort("ee_pose_command").FixValue(context, X)
    diagram.GetInputPort("gripper_command").FixValue(context, [width])


def test_the_measured_ports_publish_the_latched_reading_and_the_cameras_their_frames():
    station, arm, diagram, context = _harness(RigidTransform([0.5, 0.0, 0.4]), 0.08)
    ports.check_station_ports(station, ["franka"], ["agentview", "wrist"], hardware=True)
    sc = station.GetMyContextFromRoot(context)
    assert station.GetOutputPort("franka.ee_pose_measured").Eval(sc).translation()[2] == pytest.approx(0.4)
    np.testing.assert_array_equal(station.GetOutputPort("franka.joint_state_measured").Eval(sc),
                                  np.concatenate([np.arange(7.0), np.zeros(7)]))
    np.testing.assert_array_equal(station.GetOutputPort("franka.wrench_estimated").Eval(sc), np.arange(6.0))
    image = station.GetOutputPort("agentview.rgb_image").Eval(sc)
    assert image.data.shape == (256, 256, 4) and image.data[0, 0, 0] == 77 and image.data[0, 0, 3] == 255


def test_a_command_reaches_the_driver_once_when_it_changes_and_not_at_the_start():
    # The first update only notes the inputs (the interpreter starts where the arm is).
    station, arm, diagram, context = _harness(RigidTransform([0.5, 0.0, 0.4]), 0.08)
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.1)
    assert arm.poses == [] and arm.widths == []
    # A new setpoint and width, held for ten periods: each sent exactly once.
    _command(diagram, context, RigidTransform([0.5, 0.0, 0.42]), 0.0)
    simulator.AdvanceTo(0.2)
    assert len(arm.poses) == 1 and arm.poses[0][2] == pytest.approx(0.42)
    assert arm.widths == [0.0]


def test_a_refused_setpoint_is_logged_and_the_arm_holds():
    station, arm, diagram, context = _harness(RigidTransform([0.5, 0.0, 0.4]), 0.08, z_max=0.41)
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.05)
    _command(diagram, context, RigidTransform([0.5, 0.0, 0.45]), 0.08)
    simulator.AdvanceTo(0.2)
    (refusal,) = station.refusals(context)
    assert refusal.arm == "franka" and "too high" in refusal.message
    assert arm.holds == 1 and arm.poses == []     # refused once, not retried every period
    assert not station.fault(context)


def test_a_driver_fault_holds_the_arms_and_stops_the_loop_with_its_message():
    station, arm, diagram, context = _harness(RigidTransform([0.5, 0.0, 0.4]), 0.08)
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.05)
    arm.fail = "lost the robot"
    simulator.AdvanceTo(1.0)                       # returns at the fault
    assert station.fault(context) == "arm: lost the robot"
    assert context.get_time() < 0.1 and arm.holds == 1


def test_the_feedback_watch_leaves_out_a_stall_but_still_finds_a_starved_lost_link():
    watch = FeedbackWatch(stall=0.05)
    watch.heard(0.0)
    t = 0.0
    for _ in range(40):                   # silent for 0.2 s at 200 Hz: all of it counts
        t += 0.005
        silence = watch.silence(t)
    assert 0.19 < silence < 0.21
    watch.heard(t)
    assert watch.silence(t + 2.0) == pytest.approx(0.05)      # a 2 s stall counts 0.05 s
    t += 2.0
    ticks = 0
    while watch.silence(t) <= 0.5:        # starved: a tick every 0.2 s, nothing heard
        t += 0.2
        ticks += 1
    assert ticks == 10                    # 0.05 s a tick: found, later but found

