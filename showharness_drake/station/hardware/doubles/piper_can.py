"""A CAN-level AgileX Piper: a peer that takes the frames piper_sdk sends and
answers with the feedback frames piper_sdk parses, so the real SDK, and the
driver on top of it, run unchanged against it. The tests run it on python-can's
`virtual` bus (in their own process; this kernel has no CAN or vcan);
`showharness double piper` on `udp_multicast_group` (group_bus.py), which
reaches `showharness run` in another process.

Frame layouts follow piper_sdk 0.6.2's V2 protocol (big-endian, positions in
0.001 mm, angles in 0.001 deg); the encoding here is this module's own.
Its kinematics come from the SDK's modified-DH table (Craig convention, the
table with the 2 deg joint 2/3 offsets) and its joint limits from the SDK's
parameter table: nothing of this project's model is used, so a test that
measures the tool here checks the driver's IK against an independent arm.

What it models: motors enabled per joint (0x471), CAN control + MOVE J mode
(0x151), joint targets (0x155-0x157) followed per joint at the spec sheet's
joint speeds times the commanded speed percentage and held inside the joint
limits, the gripper (0x159) at a finite finger speed, e-stop/resume (0x150),
the firmware query (0x4AF). Faults a test injects: feedback stops, motors
drop their enable, the e-stop is pressed.
"""

from __future__ import annotations

import collections
import logging
import struct
import threading
import time

import can
import numpy as np

from showharness_drake.station.hardware.doubles import group_bus

log = logging.getLogger(__name__)

# Frames the SDK sends.
ESTOP = 0x150                # MotionCtrl_1: byte 0 0x01 stop, 0x02 resume
MOTION_MODE = 0x151          # MotionCtrl_2: ctrl mode, move mode, speed %, mit mode, ...
END_POSE_CMD = (0x152, 0x153, 0x154)
JOINT_CMD = (0x155, 0x156, 0x157)
GRIPPER_CMD = 0x159
ENABLE = 0x471               # byte 0 motor (1-6, 7 = all), byte 1 0x02 enable / 0x01 disable
FIRMWARE = 0x4AF
# Frames the SDK parses.
STATUS = 0x2A1
END_POSE = (0x2A2, 0x2A3, 0x2A4)
JOINTS = (0x2A5, 0x2A6, 0x2A7)
GRIPPER = 0x2A8
HIGH_SPEED = tuple(range(0x251, 0x257))
LOW_SPEED = tuple(range(0x261, 0x267))
FEEDBACK = frozenset((STATUS, *END_POSE, *JOINTS, GRIPPER, *HIGH_SPEED, *LOW_SPEED))

CTRL_STANDBY, CTRL_CAN = 0x00, 0x01
MOVE_J = 0x01
ARM_NORMAL, ARM_ESTOP = 0x00, 0x01
DRIVER_ENABLED_BIT = 1 << 6
GRIPPER_HOMED_BIT = 1 << 7

# The SDK's modified-DH table (piper_sdk kinematics, dh_is_offset=1): mm, deg.
DH_A = [0.0, 0.0, 285.03, -21.98, 0.0, 0.0]
DH_ALPHA = [0.0, -90.0, 0.0, 90.0, -90.0, 90.0]
DH_D = [123.0, 0.0, 0.0, 250.75, 0.0, 91.0]
DH_THETA = [0.0, -172.22, -102.78, 0.0, 0.0, 0.0]
# The SDK's joint limit table (deg) and the spec sheet's joint speeds (deg/s).
JOINT_LIMITS_DEG = [(-150, 150), (0, 180), (-170, 0), (-100, 100), (-70, 70), (-120, 120)]
MAX_JOINT_SPEED_DEG = [180, 195, 180, 225, 225, 225]
GRIPPER_MAX_STROKE = 0.070   # m between the fingers
GRIPPER_SPEED = 0.10         # m/s of the opening
FIRMWARE_VERSION = b"S-V1.6-3"


def _link(alpha_deg, a_mm, theta, d_mm) -> np.ndarray:
    """Craig's modified-DH link transform: RotX(alpha) TransX(a) RotZ(theta) TransZ(d), in m."""
    ca, sa = np.cos(np.radians(alpha_deg)), np.sin(np.radians(alpha_deg))
    ct, st = np.cos(theta), np.sin(theta)
    a, d = a_mm / 1000.0, d_mm / 1000.0
    return np.array([[ct, -st, 0.0, a],
                     [st * ca, ct * ca, -sa, -sa * d],
                     [st * sa, ct * sa, ca, ca * d],
                     [0.0, 0.0, 0.0, 1.0]])


def flange_pose(q) -> np.ndarray:
    """The flange (link 6) in the arm's base frame, 4x4, metres; q in rad (SDK zero)."""
    T = np.eye(4)
    for i in range(6):
        T = T @ _link(DH_ALPHA[i], DH_A[i], q[i] + np.radians(DH_THETA[i]), DH_D[i])
    return T


def roll_pitch_yaw(R: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), as the arm reports its end pose (rad)."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def _pack_i32_pair(a: int, b: int) -> bytes:
    return struct.pack(">ii", int(a), int(b))


def _mdeg(rad) -> int:
    return int(round(np.degrees(rad) * 1000))


class PiperCanDouble:
    """One Piper on `channel` of python-can's virtual bus. `start()` runs its
    control/feedback loop in a thread at `feedback_rate`; `close()` stops it.

    `q0`: the joints it powers up at (rad). Everything a test reads or
    injects goes through the methods below; they are thread-safe."""

    def __init__(self, channel: str, q0, *, feedback_rate: float = 200.0,
                 low_speed_every: int = 10, gripper_width: float = 0.0,
                 interface: str = "virtual"):
        self.channel, self.interface = channel, interface
        self._period = 1.0 / feedback_rate
        self._low_speed_every = low_speed_every
        self._lock = threading.Lock()
        self._q = np.array(q0, float)
        self._v = np.zeros(6)
        self._target = self._q.copy()
        self._partial_target = self._q.copy()
        self._enabled = [False] * 6
        self._ctrl_mode = CTRL_STANDBY
        self._move_mode = MOVE_J
        self._speed_percent = 0
        self._estop = False
        self._gripper = float(gripper_width)
        self._gripper_target = float(gripper_width)
        self._gripper_effort = 0
        self._gripper_enabled = False
        self._feedback_on = True
        self._reply_firmware = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._bus: can.BusABC | None = None
        # What a test inspects: each complete joint target (monotonic time, rad),
        # each gripper command, counts of every frame id received.
        self.joint_targets: collections.deque = collections.deque(maxlen=20000)
        self.gripper_commands: list[tuple[float, float, int, int]] = []
        self.received = collections.Counter()
        self.clamped_targets = 0

    # -- lifecycle -----------------------------------------------------------
    def start(self) -> "PiperCanDouble":
        if self.interface == group_bus.INTERFACE:
            group_bus.register()
            self._bus = can.Bus(interface=self.interface, channel=self.channel)
        else:
            self._bus = can.Bus(interface=self.interface, channel=self.channel,
                                receive_own_messages=False)
        self._thread = threading.Thread(target=self._run, name=f"piper-double-{self.channel}",
                                        daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    @property
    def running(self) -> bool:
        """Its loop runs (started, not closed, not died of an error)."""
        return self._thread is not None and self._thread.is_alive()

    # -- what a test reads ---------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        with self._lock:
            return self._q.copy()

    @property
    def enabled(self) -> bool:
        with self._lock:
            return all(self._enabled)

    @property
    def ctrl_mode(self) -> int:
        with self._lock:
            return self._ctrl_mode

    @property
    def gripper_width(self) -> float:
        with self._lock:
            return self._gripper

    def tool_pose(self, tcp_offset: float) -> np.ndarray:
        """The tool frame `tcp_offset` m out of the flange along its z, in the base frame."""
        T = flange_pose(self.q)
        T[:3, 3] += T[:3, 2] * tcp_offset
        return T

    # -- faults a test injects -----------------------------------------------
    def stop_feedback(self) -> None:
        """The arm falls silent (a cable pulled, the controller hung)."""
        with self._lock:
            self._feedback_on = False

    def resume_feedback(self) -> None:
        with self._lock:
            self._feedback_on = True

    def drop_enable(self) -> None:
        """Every joint driver drops its enable (a power or driver fault)."""
        with self._lock:
            self._enabled = [False] * 6
            self._target = self._q.copy()

    def press_estop(self) -> None:
        """The e-stop: the arm stops where it is and reports it."""
        with self._lock:
            self._estop = True
            self._target = self._q.copy()

    # -- the loop ------------------------------------------------------------
    def _run(self) -> None:
        tick, last = 0, time.monotonic()
        next_time = last
        while not self._stop.is_set():
            self._drain()
            now = time.monotonic()
            self._integrate(now - last)
            last = now
            self._send_feedback(low_speed=tick % self._low_speed_every == 0)
            tick += 1
            next_time += self._period
            delay = next_time - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_time = time.monotonic()    # fell behind: no burst to catch up

    def _drain(self) -> None:
        while (frame := self._bus.recv(timeout=0.0)) is not None:
            self.received[frame.arbitration_id] += 1
            self._handle(frame.arbitration_id, bytes(frame.data))

    def _handle(self, can_id: int, data: bytes) -> None:
        with self._lock:
            if can_id == ENABLE:
                motor, flag = data[0], data[1]
                joints = range(6) if motor in (7, 0xFF) else [motor - 1] if 1 <= motor <= 6 else []
                for j in joints:
                    self._enabled[j] = flag == 0x02
                if flag != 0x02:
                    self._target = self._q.copy()
            elif can_id == MOTION_MODE:
                self._ctrl_mode, self._move_mode, self._speed_percent = data[0], data[1], data[2]
            elif can_id == ESTOP:
                if data[0] == 0x01:
                    self._estop = True
                    self._target = self._q.copy()
                elif data[0] == 0x02:
                    self._estop = False
                    self._target = self._q.copy()
            elif can_id in JOINT_CMD:
                k = JOINT_CMD.index(can_id)
                a, b = struct.unpack(">ii", data[:8])
                self._partial_target[2 * k:2 * k + 2] = np.radians([a / 1000.0, b / 1000.0])
                if k == 2:      # 0x157 completes a target (the SDK sends 0x155, 0x156, 0x157)
                    self._accept_target(self._partial_target.copy())
            elif can_id == GRIPPER_CMD:
                stroke, effort = struct.unpack(">iH", data[:6])
                code = data[6]
                self.gripper_commands.append((time.monotonic(), stroke / 1e6, effort, code))
                self._gripper_enabled = code in (0x01, 0x03)
                if self._gripper_enabled:
                    self._gripper_target = float(np.clip(stroke / 1e6, 0.0, GRIPPER_MAX_STROKE))
                    self._gripper_effort = effort
            elif can_id in END_POSE_CMD:
                log.info("piper double %s: end-pose command 0x%X ignored (MOVE P is not modelled)",
                         self.channel, can_id)
            elif can_id == FIRMWARE:
                # A multicast group loops this double's own answer back to it.
                self._reply_firmware = data != FIRMWARE_VERSION
            elif can_id not in FEEDBACK:     # its own feedback, looped back by a group
                log.debug("piper double %s: frame 0x%X ignored", self.channel, can_id)

    def _accept_target(self, target: np.ndarray) -> None:
        self.joint_targets.append((time.monotonic(), target.copy()))
        lower, upper = np.radians(np.array(JOINT_LIMITS_DEG, float)).T
        held = np.clip(target, lower, upper)
        if not np.array_equal(held, target):
            self.clamped_targets += 1
        if self._moving_allowed():
            self._target = held

    def _moving_allowed(self) -> bool:
        return (all(self._enabled) and self._ctrl_mode == CTRL_CAN and self._move_mode == MOVE_J
                and not self._estop)

    def _integrate(self, dt: float) -> None:
        with self._lock:
            q_before = self._q.copy()
            if self._moving_allowed():
                rate = np.radians(MAX_JOINT_SPEED_DEG) * self._speed_percent / 100.0
                step = np.clip(self._target - self._q, -rate * dt, rate * dt)
                self._q = self._q + step
            self._v = (self._q - q_before) / dt if dt > 0 else np.zeros(6)
            if self._gripper_enabled:
                step = GRIPPER_SPEED * dt
                self._gripper += float(np.clip(self._gripper_target - self._gripper, -step, step))

    # -- feedback frames -----------------------------------------------------
    def _send_feedback(self, low_speed: bool) -> None:
        with self._lock:
            if not self._feedback_on:
                return
            q, v, enabled = self._q.copy(), self._v.copy(), list(self._enabled)
            moving = bool(np.any(np.abs(self._target - self._q) > 1e-6))
            status = bytes([self._ctrl_mode, ARM_ESTOP if self._estop else ARM_NORMAL,
                            self._move_mode, 0x00, 0x01 if moving else 0x00, 0x00, 0x00, 0x00])
            gripper = (self._gripper, self._gripper_effort,
                       (DRIVER_ENABLED_BIT if self._gripper_enabled else 0) | GRIPPER_HOMED_BIT)
            firmware, self._reply_firmware = self._reply_firmware, False
        frames = [(STATUS, status)]
        T = flange_pose(q)
        x, y, z = T[:3, 3] * 1e6                     # 0.001 mm
        rx, ry, rz = (_mdeg(a) for a in roll_pitch_yaw(T[:3, :3]))
        frames += [(END_POSE[0], _pack_i32_pair(round(x), round(y))),
                   (END_POSE[1], _pack_i32_pair(round(z), rx)),
                   (END_POSE[2], _pack_i32_pair(ry, rz))]
        frames += [(JOINTS[k], _pack_i32_pair(_mdeg(q[2 * k]), _mdeg(q[2 * k + 1]))) for k in range(3)]
        stroke, effort, code = gripper
        frames.append((GRIPPER, struct.pack(">iHBB", int(round(stroke * 1e6)), effort, code, 0)))
        # High-speed driver info: speed (0.001 rad/s), current (0.001 A), position (0.001 rad here).
        frames += [(HIGH_SPEED[j], struct.pack(">hhi", int(round(v[j] * 1000)), 0,
                                               int(round(q[j] * 1000)))) for j in range(6)]
        if low_speed:
            # Low-speed driver info: 24.0 V, 35 C driver, 30 C motor, status bits, bus current.
            frames += [(LOW_SPEED[j], struct.pack(">HhbBH", 240, 35, 30,
                                                  DRIVER_ENABLED_BIT if enabled[j] else 0, 0))
                       for j in range(6)]
        if firmware:
            frames.append((FIRMWARE, FIRMWARE_VERSION))
        for can_id, data in frames:
            try:
                self._bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
            except can.CanError as error:      # the SDK side closed its buses
                log.debug("piper double %s: send 0x%X failed: %s", self.channel, can_id, error)
