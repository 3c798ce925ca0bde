"""HardwareStation: the station port contract (station/ports.py) bound to device drivers.

One LeafSystem with exactly the ports a simulated station has, less the
privileged ones, so the harness diagram (DecisionSystem, SemanticInterpreter)
cannot tell it from the simulation:

    <arm>.ee_pose_command, <arm>.gripper_command  --> ArmDriver.command_pose / command_gripper
    ArmDriver.read()                              --> <arm>.ee_pose_measured, joint_state_measured,
                                                      gripper_width_measured, wrench_estimated
    CameraDriver.latest()                         --> <camera>.rgb_image

A periodic update at `publish_period` latches every driver's newest reading
into the Context (the outputs are functions of that state only, so every
system reads one consistent snapshot per period) and forwards a command to
its driver only when it changed. The drivers do their device I/O in their own
threads; the periodic update never waits on a device (connect and open_hands,
before the loop starts, do).

A setpoint a driver refuses (SetpointRefused: past its own limits) is logged
in the state and the arm holds: the decision sees a unit that did not move.
Any other DriverFault holds every arm and ends the simulation loop
(ReachedTermination); the episode reads `fault()` and closes with its steps.
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from showharness_drake.scenario import Scenario
from showharness_drake.station import ports
from showharness_drake.station.hardware import make_arm_driver, make_camera_driver
from showharness_drake.station.hardware.drivers import (
    ArmDriver, ArmState, CameraDriver, CameraStalled, DriverFault, SetpointRefused)

log = logging.getLogger(__name__)

# open_hands: how close to open counts as open, and how long the hand may take.
_OPEN_TOLERANCE = 0.005  # m
_OPEN_TIMEOUT = 10.0     # s
_FIRST_FRAME_TIMEOUT = 5.0   # s
_STILL_WINDOW, _STILL_CHANGE = 0.2, 0.0002   # s, m: "still" is less than this change in that time


@dataclasses.dataclass(frozen=True)
class Refusal:
    """One command a driver refused, as the episode logs it."""

    time: float      # Context time
    arm: str
    message: str


@dataclasses.dataclass(frozen=True)
class _Latched:
    arms: dict                          # arm -> ArmState
    images: dict                        # camera -> ImageRgba8U
    sent_pose: dict                     # arm -> RigidTransform last forwarded (or first seen)
    sent_width: dict                    # arm -> float
    refusals: tuple = ()
    fault: str = ""
    started: bool = False               # the first update has run

    def __deepcopy__(self, memo):
        # Immutable: Drake clones abstract state at every unrestricted
        # update, and sharing is safe where nothing is ever mutated.
        return self


def _rgba(rgb: np.ndarray) -> ImageRgba8U:
    h, w = rgb.shape[:2]
    image = ImageRgba8U(w, h)
    data = image.mutable_data
    data[:, :, :3] = rgb
    data[:, :, 3] = 255
    return image


class HardwareStation(LeafSystem):
    """The station for a hardware scenario: `arm_drivers` by arm name and
    `camera_drivers` by camera name (built, not yet connected). The episode
    owns the lifecycle: connect() -> latch(context) -> enable() -> run -> close()."""

    kind = "hardware"

    def __init__(self, scenario: Scenario, arm_drivers: dict[str, ArmDriver],
                 camera_drivers: dict[str, CameraDriver], publish_period: float):
        super().__init__()
        self.set_name("hardware_station")
        self.scenario = scenario
        self.arm_drivers = dict(arm_drivers)
        self.camera_drivers = dict(camera_drivers)
        self.camera_names = [c.name for c in scenario.cameras]
        self.arm_names = [a.name for a in scenario.arms]
        self.publish_period = publish_period
        self._num_joints = {a.name: len(a.arm_joints) for a in scenario.arms}
        sizes = {c.name: (c.width, c.height) for c in scenario.cameras}

        initial = _Latched(
            arms={a: ArmState(0.0, np.zeros(n), np.zeros(n), RigidTransform(), 0.0, np.zeros(6))
                  for a, n in self._num_joints.items()},
            images={c: ImageRgba8U(*sizes[c]) for c in self.camera_names},
            sent_pose={}, sent_width={})
        self._state = self.DeclareAbstractState(AbstractValue.Make(initial))
        ticket = {self.abstract_state_ticket(self._state)}
        self._pose_in, self._width_in = {}, {}
        for arm, n in self._num_joints.items():
            p = lambda signal, arm=arm: ports.arm_port(arm, signal)
            self._pose_in[arm] = self.DeclareAbstractInputPort(
                p("ee_pose_command"), AbstractValue.Make(RigidTransform()))
            self._width_in[arm] = self.DeclareVectorInputPort(p("gripper_command"), 1)
            reading = lambda context, arm=arm: self._get(context).arms[arm]
            self.DeclareAbstractOutputPort(
                p("ee_pose_measured"), lambda: AbstractValue.Make(RigidTransform()),
                lambda context, out, read=reading: out.set_value(read(context).X_WT),
                prerequisites_of_calc=ticket)
            self.DeclareVectorOutputPort(
                p("joint_state_measured"), BasicVector(2 * n),
                lambda context, out, read=reading: out.SetFromVector(
                    np.concatenate([read(context).q, read(context).v])),
                prerequisites_of_calc=ticket)
            self.DeclareVectorOutputPort(
                p("gripper_width_measured"), BasicVector(1),
                lambda context, out, read=reading: out.SetAtIndex(0, read(context).gripper_width),
                prerequisites_of_calc=ticket)
            self.DeclareVectorOutputPort(
                p("wrench_estimated"), BasicVector(6),
                lambda context, out, read=reading: out.SetFromVector(read(context).wrench),
                prerequisites_of_calc=ticket)
        for camera in self.camera_names:
            self.DeclareAbstractOutputPort(
                ports.camera_port(camera), lambda: AbstractValue.Make(ImageRgba8U()),
                lambda context, out, camera=camera: out.set_value(self._get(context).images[camera]),
                prerequisites_of_calc=ticket)
        self.DeclarePeriodicUnrestrictedUpdateEvent(publish_period, 0.0, self._update)

    @property
    def diagram(self):
        """The system exposing the port contract (this one), as SimStation.diagram."""
        return self

    def over_the_same_devices(self) -> "HardwareStation":
        """A new station system over these drivers, as they are (connected or
        not): a system belongs to one diagram, and the next episode's harness
        is a new diagram around the same devices."""
        return HardwareStation(self.scenario, self.arm_drivers, self.camera_drivers,
                               self.publish_period)

    # -- lifecycle (the episode calls these; none moves an arm but enable's hold) ------
    def connect(self) -> None:
        """Open every device and wait for each camera's first frame; on a
        failure, close the ones already open."""
        try:
            for driver in self.arm_drivers.values():
                driver.connect()
            for camera in self.camera_drivers.values():
                camera.start()
            for camera in self.camera_drivers.values():
                self._first_frame(camera)
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _first_frame(camera: CameraDriver) -> None:
        """A camera may take a moment to deliver after start (a RealSense
        does); past _FIRST_FRAME_TIMEOUT its CameraStalled stands."""
        deadline = time.monotonic() + _FIRST_FRAME_TIMEOUT
        while True:
            try:
                camera.latest()
                return
            except CameraStalled:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def enable(self) -> None:
        for driver in self.arm_drivers.values():
            driver.enable()

    def hold(self) -> list[str]:
        """Every arm holds where it is; returns the errors of arms that could not."""
        errors = []
        for name, driver in self.arm_drivers.items():
            try:
                driver.hold()
            except Exception as e:  # the other arms still hold
                errors.append(f"{name}: {e}")
        return errors

    def close(self) -> None:
        """Close every driver (each holds first, where it can); safe to repeat."""
        for driver in [*self.arm_drivers.values(), *self.camera_drivers.values()]:
            try:
                driver.close()
            except Exception as e:  # closing the others matters more
                log.warning("closing %s: %s", driver.kind, e)

    def versions(self) -> dict:
        """Per device: the driver kind and its library/device versions (metadata.json)."""
        out = {}
        for name, driver in [*self.arm_drivers.items(), *self.camera_drivers.items()]:
            try:
                versions = driver.versions()
            except Exception as e:
                versions = {"error": str(e)}
            out[name] = {"driver": driver.kind, **versions}
        return out

    def readings(self) -> tuple[dict[str, ArmState], dict[str, np.ndarray]]:
        """Every arm's state and every camera's frame now, straight from the
        drivers (DriverFault if one fails): what --dry-run prints."""
        return ({name: driver.read() for name, driver in self.arm_drivers.items()},
                {name: self.camera_drivers[name].latest() for name in self.camera_names})

    def open_hands(self) -> None:
        """Open every hand that is not open, and wait for it: the harness (as
        in simulation) starts each episode with the hand open, and the first
        unit must not queue behind this motion."""
        waiting = {}
        for arm in self.scenario.arms:
            driver, width = self.arm_drivers[arm.name], arm.embodiment.gripper_open_width
            if abs(driver.read().gripper_width - width) > _OPEN_TOLERANCE:
                driver.command_gripper(width)
                waiting[arm.name] = width
        deadline = time.monotonic() + _OPEN_TIMEOUT
        previous = {}
        while waiting:
            time.sleep(_STILL_WINDOW)
            for name, width in list(waiting.items()):
                now = self.arm_drivers[name].read().gripper_width
                # Open and still: the hand has finished the command, so the
                # first gripper unit does not wait behind it.
                if (abs(now - width) <= _OPEN_TOLERANCE
                        and abs(now - previous.get(name, np.inf)) < _STILL_CHANGE):
                    del waiting[name]
                previous[name] = now
            if waiting and time.monotonic() > deadline:
                raise DriverFault(", ".join(waiting), f"the hand did not open within {_OPEN_TIMEOUT:g} s")

    def latch(self, root_context) -> None:
        """Put the devices' current readings into the Context, before the
        Simulator initializes: the interpreters start their setpoints at the
        measured tool poses."""
        context = self.GetMyMutableContextFromRoot(root_context)
        arms, frames = self.readings()
        current = self._get(context)
        context.SetAbstractState(self._state, dataclasses.replace(
            current, arms=arms, images={c: _rgba(f) for c, f in frames.items()}))

    def check(self, root_context) -> str:
        """Read every device now, between periodic updates (a paused episode:
        GUMI waiting for a key): "" when all are well, else the fault, which
        holds every arm and stops the station as its periodic update would."""
        context = self.GetMyMutableContextFromRoot(root_context)
        current = self._get(context)
        if current.fault:
            return current.fault
        try:
            self.readings()
        except DriverFault as e:
            current = dataclasses.replace(current, fault=self._hold_on(e))
            context.SetAbstractState(self._state, current)
        return current.fault

    def _hold_on(self, fault: DriverFault) -> str:
        """Hold every arm after `fault`: the fault's message, with any arm that could not hold."""
        problems = self.hold()
        message = str(fault) + (f" (and could not hold: {'; '.join(problems)})" if problems else "")
        log.error("driver fault: %s", message)
        return message

    # -- what the episode reads --------------------------------------------------------
    def _get(self, context) -> _Latched:
        return context.get_abstract_state(self._state).get_value()

    def fault(self, root_context) -> str:
        """"" or the driver fault that stopped the station."""
        return self._get(self.GetMyContextFromRoot(root_context)).fault

    def refusals(self, root_context) -> tuple[Refusal, ...]:
        return self._get(self.GetMyContextFromRoot(root_context)).refusals

    def measured(self, root_context) -> dict[str, ArmState]:
        return dict(self._get(self.GetMyContextFromRoot(root_context)).arms)

    # -- the periodic update -----------------------------------------------------------
    def _update(self, context, state):
        current = self._get(context)
        if current.fault:
            return EventStatus.ReachedTermination(self, f"driver fault: {current.fault}")
        t = context.get_time()
        sent_pose, sent_width = dict(current.sent_pose), dict(current.sent_width)
        refusals = list(current.refusals)
        try:
            arms = {name: driver.read() for name, driver in self.arm_drivers.items()}
            for name, driver in self.arm_drivers.items():
                # A copy: Eval hands out the cache entry, which the next update overwrites.
                X = RigidTransform(self._pose_in[name].Eval(context))
                width = float(self._width_in[name].Eval(context)[0])
                if not current.started:
                    # The interpreters start where the arms are (open_hands): nothing to send.
                    sent_pose[name], sent_width[name] = X, width
                if name not in sent_pose or not X.IsExactlyEqualTo(sent_pose[name]):
                    sent_pose[name] = X
                    if not _accepted(driver.command_pose, X, t, name, refusals):
                        driver.hold()
                if sent_width.get(name) != width:
                    sent_width[name] = width
                    _accepted(driver.command_gripper, width, t, name, refusals)
            images = {name: _rgba(self.camera_drivers[name].latest()) for name in self.camera_names}
        except DriverFault as e:
            message = self._hold_on(e)
            state.get_mutable_abstract_state(self._state).set_value(
                dataclasses.replace(current, refusals=tuple(refusals), fault=message))
            return EventStatus.ReachedTermination(self, f"driver fault: {message}")
        state.get_mutable_abstract_state(self._state).set_value(_Latched(
            arms=arms, images=images, sent_pose=sent_pose, sent_width=sent_width,
            refusals=tuple(refusals), started=True))
        return EventStatus.Succeeded()


def build_hardware_station(scenario: Scenario, publish_period: float | None = None) -> HardwareStation:
    """The drivers the scenario names, wrapped in the port contract (nothing
    is connected yet). `publish_period` defaults to half the decision's check
    period, so each check sees a reading at most that old."""
    if not scenario.is_hardware:
        raise ValueError("build_hardware_station needs a hardware scenario (drivers named)")
    arms = {arm.name: make_arm_driver(scenario, arm) for arm in scenario.arms}
    cameras = {camera.name: make_camera_driver(camera, scenario.camera_drivers[camera.name])
               for camera in scenario.cameras}
    period = publish_period or scenario.decision.check_period / 2
    station = HardwareStation(scenario, arms, cameras, period)
    ports.check_station_ports(station, station.arm_names, station.camera_names, hardware=True)
    return station


def _accepted(command, value, t: float, arm: str, refusals: list) -> bool:
    """Send one command; a refusal is logged and kept for the step rows."""
    try:
        command(value)
    except SetpointRefused as e:
        log.warning("%s", e)
        refusals.append(Refusal(t, arm, str(e)))
        return False
    return True
