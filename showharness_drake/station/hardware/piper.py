"""An AgileX Piper through piper_sdk (`C_PiperInterface_V2`) over python-can.

The interpreter's tool setpoint becomes joint targets by the inverse
kinematics the simulated Piper uses (station/unit_motion.py, built by
station/safety_projection.py: the arm's control plant and self-collision
model, seeded at the joints the arm holds, no branch flip, the tool in the
workspace box along the joint line), checked against the joint limits
less the driver's margin, and streamed by this driver's own thread at the
configured rate, each step capped by the joint-speed and tool-speed limits
(piper_motion.py; the arm runs in CAN control, MOVE J, and follows each
small step). The same thread watches the feedback frames: joint angles
become the measured state, with the tool pose by forward kinematics of the
control plant; stale feedback, an e-stop, motors that drop their enable,
or the arm leaving CAN control are faults, and the stream then holds the
last target.

Joint order: the scenario's `arm_joints` are the Piper's joints 1-6 in the
SDK's order; the SDK's zero is the model's zero (models/agilex/README.md),
so angles go over CAN unchanged (0.001 deg), gripper strokes in 0.001 mm.
"""

from __future__ import annotations

import collections
import dataclasses
import importlib.metadata
import logging
import threading
import time
import warnings
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform

import showharness_drake.station.hardware.safety as safety
from showharness_drake.station.hardware.config import PiperCanDriver
from showharness_drake.station.hardware.doubles import group_bus
from showharness_drake.station.hardware.drivers import (
    ArmDriver, ArmState, DriverFault, FeedbackWatch, SetpointRefused)
from showharness_drake.station.hardware.piper_motion import JointVelocity, PiperKinematics
from showharness_drake.station.arm_models import make_control_plant
from showharness_drake.station.safety_projection import arm_unit_motion

log = logging.getLogger(__name__)

# How long the arm may take to answer at all, and to report every joint
# enabled / CAN control after the request (the SDK's demos allow 5 s).
CONNECT_TIMEOUT = 2.0        # s
ENABLE_TIMEOUT = 5.0         # s
ENABLE_RETRY = 0.1           # s between enable / mode requests while waiting
FIRMWARE_WAIT = 1.0          # s connect waits for the firmware version's answer
# MOVE J at full speed: the stream sets the pace (each target is one period's
# capped step ahead), the arm follows each step at once; if the stream stops,
# the arm stops one step on.
MOVE_SPEED_PERCENT = 100
CTRL_CAN, MOVE_J, POSITION_VELOCITY = 0x01, 0x01, 0x00
ARM_ESTOP = 0x01
GRIPPER_ENABLE = 0x01
PIPER_JOINTS = 6


def _mdeg(q_rad) -> list[int]:
    return [int(round(a)) for a in np.degrees(q_rad) * 1000.0]


class PiperArm(ArmDriver):
    kind = "piper_can"

    def __init__(self, scenario, arm, config: PiperCanDriver):
        if len(arm.arm_joints) != PIPER_JOINTS:
            raise ValueError(f"arm {arm.name!r}: a Piper has {PIPER_JOINTS} arm joints, "
                             f"the scenario names {len(arm.arm_joints)}")
        self.device = f"piper {arm.name} ({config.interface}:{config.channel})"
        self._config, self._limits = config, config.limits
        self._names = list(arm.arm_joints)
        self._open_width = arm.embodiment.gripper_open_width
        plant = make_control_plant(scenario, arm)
        index = np.array([plant.GetJointByName(n).position_start() for n in arm.arm_joints])
        self._lower = plant.GetPositionLowerLimits()[index]
        self._upper = plant.GetPositionUpperLimits()[index]
        # Used by the stream thread only (and connect(), before it starts).
        self._kinematics = PiperKinematics(plant, arm.tcp_frame, index)
        self._plant_index = index
        # The interpreter's check's plan (the arm's self-collision model, no
        # branch flip, the tool in the box along the joint line the stream
        # follows, home as the fallback seed), with the limit margin of this
        # driver's own check, a hair wider, so every solution passes it.
        self._motion = arm_unit_motion(scenario, dataclasses.replace(arm, driver=config))
        self._period = 1.0 / config.stream_rate

        self._sdk = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._state: ArmState | None = None
        self._joint_stamp = 0.0          # the SDK's stamp of the newest joint feedback
        # A gap of 3 stream periods between ticks means the process stood still.
        self._stall = max(0.05, 3 * self._period)
        self._watch = FeedbackWatch(self._stall)
        self._velocity = JointVelocity(PIPER_JOINTS)
        self._q_cmd: np.ndarray | None = None    # the target streamed now
        self._q_goal: np.ndarray | None = None   # where the stream is heading
        self._gripper_goal: float | None = None
        self._gripper_sent: float | None = None
        self._enabled = False
        self._fault: DriverFault | None = None
        # The last setpoint and its answer (None: accepted, or the refusal): a
        # station that passes the same setpoint every period costs no IK.
        self._last_setpoint = None
        self._last_refusal: SetpointRefused | None = None
        # The stream thread's tick times (time.monotonic()), for the bench.
        self.stream_ticks: collections.deque = collections.deque(maxlen=20000)

    # -- lifecycle -----------------------------------------------------------
    def connect(self) -> None:
        if self._sdk is not None:
            return
        from piper_sdk import C_PiperInterface_V2
        config = self._config
        if config.interface == "socketcan":
            self._check_socketcan_up(config.channel)
        elif config.interface == group_bus.INTERFACE:    # `showharness double piper`'s bus
            group_bus.register()
        # The SDK keeps one interface per channel name and reuses it.
        sdk = C_PiperInterface_V2(config.channel, judge_flag=False, can_auto_init=False)
        # Fresh feedback only: a reused interface still holds the last session's.
        stale_stamp = sdk.GetArmJointMsgs().time_stamp
        with warnings.catch_warnings():
            # piper_sdk 0.6.2 opens its buses with python-can's deprecated `bustype=`.
            warnings.filterwarnings("ignore", "The 'bustype' argument", DeprecationWarning)
            try:
                sdk.CreateCanBus(config.channel, bustype=config.interface, judge_flag=False)
            except ConnectionError as error:
                raise DriverFault(self.device, f"cannot open the CAN bus: {error}") from None
            sdk.ConnectPort()
        self._sdk = sdk
        deadline = time.monotonic() + CONNECT_TIMEOUT
        while sdk.GetArmJointMsgs().time_stamp == stale_stamp:
            if time.monotonic() > deadline:
                self._disconnect()
                raise DriverFault(self.device, f"no feedback from the arm within {CONNECT_TIMEOUT:g} s "
                                               "(is it powered, and the CAN adapter plugged in?)")
            time.sleep(0.005)
        # ConnectPort asks the firmware version; the answer comes on its own
        # time (under load, after the first feedback). Wait a little for it, so
        # metadata.json names it; firmware that never answers is no fault.
        deadline = time.monotonic() + FIRMWARE_WAIT
        while not isinstance(sdk.GetPiperFirmwareVersion(), str) and time.monotonic() < deadline:
            time.sleep(0.01)
        self._watch = FeedbackWatch(self._stall)
        self._poll_feedback(time.monotonic())
        with self._lock:
            self._q_cmd = self._state.q.copy()
            self._q_goal = self._q_cmd.copy()
        self._stop.clear()
        self._thread = threading.Thread(target=self._stream, name=f"piper-stream-{config.channel}",
                                        daemon=True)
        self._thread.start()

    def _check_socketcan_up(self, channel: str) -> None:
        state = Path(f"/sys/class/net/{channel}/operstate")
        hint = f"bring it up: sudo ip link set {channel} up type can bitrate 1000000"
        if not state.exists():
            raise DriverFault(self.device, f"no CAN interface {channel!r} (is the USB-CAN adapter "
                                           f"plugged in?); then {hint}")
        # A CAN link reports "up" or, with some adapters, "unknown" once up.
        if state.read_text().strip() not in ("up", "unknown"):
            raise DriverFault(self.device, f"CAN interface {channel!r} is down; {hint}")

    def enable(self) -> None:
        sdk = self._require_connected()
        self._last_setpoint = None
        with self._lock:
            # Enabling again clears a fault; the checks below, then the
            # stream thread, find it again if it persists.
            self._enabled = False
            self._fault = None
        status = sdk.GetArmStatus()
        # CAN timestamps are wall-clock seconds (python-can's virtual bus and SocketCAN).
        fresh = time.time() - status.time_stamp < self._limits.state_timeout
        if fresh and status.arm_status.arm_status == ARM_ESTOP:
            raise DriverFault(self.device, "the arm reports an emergency stop; release it, "
                                           "then enable again")
        deadline = time.monotonic() + ENABLE_TIMEOUT
        # Each answer must come from a frame newer than the first request:
        # a reused SDK interface still holds the last session's readings.
        self._request_until(
            lambda: sdk.EnableArm(7), lambda: sdk.GetArmLowSpdInfoMsgs().time_stamp,
            lambda: all(sdk.GetArmEnableStatus()), deadline,
            lambda: f"joints {self._disabled_joints()} did not report enabled")
        self._request_until(
            lambda: sdk.MotionCtrl_2(CTRL_CAN, MOVE_J, MOVE_SPEED_PERCENT, POSITION_VELOCITY),
            lambda: sdk.GetArmStatus().time_stamp,
            lambda: sdk.GetArmStatus().arm_status.ctrl_mode == CTRL_CAN, deadline,
            lambda: "the arm did not switch to CAN control")
        if sdk.GetArmStatus().arm_status.arm_status == ARM_ESTOP:
            raise DriverFault(self.device, "the arm reports an emergency stop; release it, "
                                           "then enable again")
        state = self.read()
        with self._lock:
            # Hold where it is; the gripper too, at its measured opening.
            self._q_cmd = state.q.copy()
            self._q_goal = state.q.copy()
            self._gripper_goal = float(np.clip(state.gripper_width, 0.0, self._open_width))
            self._gripper_sent = None
            self._enabled = True
        log.info("%s: enabled, CAN control, MOVE J", self.device)

    def _request_until(self, request, stamp, done, deadline: float, failure) -> None:
        first = stamp()
        while True:
            request()
            time.sleep(ENABLE_RETRY)
            if stamp() != first and done():
                return
            if time.monotonic() > deadline:
                raise DriverFault(self.device, f"{failure()} within {ENABLE_TIMEOUT:g} s")

    def _disabled_joints(self) -> list[int]:
        return [i + 1 for i, on in enumerate(self._sdk.GetArmEnableStatus()) if not on]

    def read(self) -> ArmState:
        state = self._published_state()
        limit = self._limits.state_timeout
        if not self._watch.judged(state.stamp, limit):
            raise DriverFault(self.device, f"the stream thread did not tick within {limit:g} s; "
                                           f"the last joint feedback came "
                                           f"{time.monotonic() - state.stamp:.2f} s ago")
        return self._published_state()

    def _published_state(self) -> ArmState:
        with self._lock:
            if self._fault is not None:
                raise self._fault
            state = self._state
        if state is None:
            raise DriverFault(self.device, "not connected")
        return state

    def command_pose(self, X_WT) -> None:
        state = self.read()
        self._require_enabled()
        if self._last_setpoint is not None and X_WT.IsExactlyEqualTo(self._last_setpoint):
            if self._last_refusal is not None:
                raise self._last_refusal
            return
        try:
            q = self._joint_targets_for(X_WT, state)
        except SetpointRefused as refused:
            log.warning("refused: %s", refused)
            self._last_setpoint, self._last_refusal = RigidTransform(X_WT), refused
            raise
        with self._lock:
            if self._fault is not None:
                raise self._fault
            self._q_goal = q
        self._last_setpoint, self._last_refusal = RigidTransform(X_WT), None

    def _joint_targets_for(self, X_WT, state: ArmState) -> np.ndarray:
        """The IK solution for the setpoint, seeded at the held goal, its joint
        line from the streamed target checked; SetpointRefused beyond the jump
        limits, out of reach, off that line's rules, or within the joint-limit margin."""
        safety.check_setpoint(self.device, state.X_WT, X_WT, self._limits)
        with self._lock:
            seed = self._kinematics.to_plant(self._q_goal)
            held = self._kinematics.to_plant(self._q_cmd)
        reach = self._motion.plan(X_WT, held, seed)
        if not reach.ok:
            raise SetpointRefused(self.device, f"no joint solution for the setpoint: {reach.reason}")
        q = reach.q[self._plant_index]
        safety.check_joint_targets(self.device, q, self._lower, self._upper, self._limits, self._names)
        return q

    def command_gripper(self, width: float) -> None:
        self._require_enabled()
        width = float(width)
        if not -1e-6 <= width <= self._open_width + 1e-6:   # NaN refused too
            refused = SetpointRefused(self.device, f"gripper width {width:.4f} m is outside "
                                                   f"[0, {self._open_width:g}] m")
            log.warning("refused: %s", refused)
            raise refused
        with self._lock:
            self._gripper_goal = min(max(width, 0.0), self._open_width)

    def hold(self) -> None:
        self._last_setpoint = None      # a setpoint after a hold is solved afresh
        with self._lock:
            if self._q_cmd is not None:
                self._q_goal = self._q_cmd.copy()
            if self._fault is not None and self._fault.recoverable:
                self._fault = None      # the stream thread raises it again if it persists

    def close(self) -> None:
        if self._sdk is None:
            return
        self.hold()
        if self._thread is not None:
            time.sleep(2 * self._period)   # the hold target goes out at least once
            self._stop.set()
            self._thread.join(timeout=1.0)
            self._thread = None
        if self._enabled:
            self._sdk.DisableArm(7)
            self._enabled = False
            log.info("%s: disabled", self.device)
        self._disconnect()

    def _disconnect(self) -> None:
        self._sdk.DisconnectPort()
        self._sdk = None

    def versions(self) -> dict[str, str]:
        import can
        versions = {"piper_sdk": importlib.metadata.version("piper_sdk"),
                    "python-can": can.__version__}
        if self._sdk is not None:
            firmware = self._sdk.GetPiperFirmwareVersion()
            if isinstance(firmware, str):   # the SDK answers a negative code until the arm replied
                versions["piper_firmware"] = firmware
        return versions

    def _require_connected(self):
        if self._sdk is None:
            raise DriverFault(self.device, "not connected (connect() first)")
        return self._sdk

    def _require_enabled(self) -> None:
        self._require_connected()
        if not self._enabled:
            raise DriverFault(self.device, "not enabled (enable() first)")

    # -- the stream thread ---------------------------------------------------
    def _stream(self) -> None:
        next_time = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            self.stream_ticks.append(now)
            try:
                self._poll_feedback(now)
                self._send_targets()
            except Exception as e:      # a send on a bus gone down: a fault, never a silent end
                with self._lock:
                    if self._fault is None:
                        self._fault = DriverFault(self.device, f"the stream thread stopped: "
                                                               f"{type(e).__name__}: {e}")
                log.error("%s", self._fault)
                self._watch.tick_done(now)
                return
            self._watch.tick_done(now)
            next_time += self._period
            delay = next_time - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_time = time.monotonic()   # late: no burst of catch-up steps

    def _poll_feedback(self, now: float) -> None:
        """The newest feedback into the state; faults from what it says."""
        sdk = self._sdk
        joints = sdk.GetArmJointMsgs()
        stamp = joints.time_stamp
        fault = None
        if stamp != self._joint_stamp:
            js = joints.joint_state
            q = np.radians([js.joint_1, js.joint_2, js.joint_3, js.joint_4, js.joint_5,
                            js.joint_6]) / 1000.0
            v = self._velocity.add(stamp, q)
            width = sdk.GetArmGripperMsgs().gripper_state.grippers_angle / 1e6
            state = ArmState(stamp=now, q=q, v=v, X_WT=self._kinematics.tool_pose(q),
                             gripper_width=width, wrench=np.zeros(6))
            self._joint_stamp = stamp
            self._watch.heard(now)
            with self._lock:
                self._state = state
        elif self._state is not None and (silence := self._watch.silence(now)) > self._limits.state_timeout:
            fault = DriverFault(self.device, f"no joint feedback for {silence:.2f} s "
                                             f"(limit {self._limits.state_timeout:g} s)",
                                recoverable=True)
        if fault is None and self._enabled:
            fault = self._arm_fault(sdk)
        if fault is not None:
            with self._lock:
                new = self._fault is None
                if new:
                    self._fault = fault
                    self._q_goal = self._q_cmd.copy() if self._q_cmd is not None else None
            if new:
                log.error("%s; holding", fault)

    def _arm_fault(self, sdk) -> DriverFault | None:
        status = sdk.GetArmStatus().arm_status
        if status.arm_status == ARM_ESTOP:
            return DriverFault(self.device, "emergency stop reported by the arm")
        if status.ctrl_mode != CTRL_CAN:
            return DriverFault(self.device, f"the arm left CAN control (mode 0x{status.ctrl_mode:02X})")
        if not all(sdk.GetArmEnableStatus()):
            return DriverFault(self.device, f"joints {self._disabled_joints()} lost their enable")
        return None

    def _send_targets(self) -> None:
        with self._lock:
            if not self._enabled or self._q_cmd is None:
                return
            if self._fault is None:
                self._q_cmd = self._kinematics.step(self._q_cmd, self._q_goal, self._period,
                                                    self._limits)
            q_cmd = self._q_cmd.copy()   # in a fault: the held target, unchanged
            gripper = self._gripper_goal if self._gripper_goal != self._gripper_sent else None
            self._gripper_sent = self._gripper_goal
        self._sdk.JointCtrl(*_mdeg(q_cmd))
        if gripper is not None:
            self._sdk.GripperCtrl(int(round(gripper * 1e6)),
                                  int(round(self._config.gripper_effort * 1000)), GRIPPER_ENABLE, 0)
