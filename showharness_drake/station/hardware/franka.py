"""FrankaArm: a Franka arm (FR3 or Panda) and its hand through franky.

franky (`pip install franky-control`) speaks libfranka's protocol; its own
1 kHz control thread runs each motion. This driver adds one I/O thread of its
own (`io_period`) that reads the robot state, turns it into the scenario's
terms (tool pose by forward kinematics of the scenario's arm model, its base
where the scenario welds it), starts motions and gripper commands, and
watches for errors. The ArmDriver methods only hand values to that thread.

Motion: a pose setpoint becomes one asynchronous franky CartesianMotion to the
target (a newer setpoint replaces it mid-way); franky plans it within the
arm's Cartesian limits scaled by `dynamics_factor`, and the velocity factor of
each motion is cut further so the tool stays under `limits.max_tool_speed`
and `limits.max_tool_rotation_speed_deg`. Before it is sent, a setpoint must
be within the jump limits of the measured tool pose, and its joint solution
(inverse kinematics on the arm model, seeded at the measured joints) within
the model's joint limits less the margin: the FR3's limits for an FR3 model.

Errors: a reflex (franky ControlException) gets one automatic
recover_from_errors() per connection and the arm then holds (the unit in
flight does not finish); a second one, a lost connection or robot state that
stops advancing for `limits.state_timeout` is a DriverFault.
"""

from __future__ import annotations

import collections
import importlib.metadata
import logging
import threading
import time

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve

from showharness_drake.extras import install_hint
from showharness_drake.scenario import ArmConfig, Scenario
from showharness_drake.station.arm_models import make_control_plant
import showharness_drake.station.hardware.safety as safety
from showharness_drake.station.hardware.config import FrankyDriver
from showharness_drake.station.hardware.drivers import (
    ArmDriver, ArmState, DriverFault, FeedbackWatch, SetpointRefused)
from showharness_drake.station.parsing import arm_base_weld

log = logging.getLogger(__name__)


class FrankaArm(ArmDriver):
    kind = "franky"
    io_period = 0.005          # s: the driver threads' loops
    connect_timeout = 10.0     # s

    def __init__(self, scenario: Scenario, arm: ArmConfig, config: FrankyDriver):
        self.device = f"{arm.name} (Franka at {config.host})"
        self._config, self._limits = config, config.limits
        self._arm = arm
        self._plant = make_control_plant(scenario, arm)
        self._fk_context = self._plant.CreateDefaultContext()   # the I/O thread's
        self._ik_context = self._plant.CreateDefaultContext()   # command_pose's
        self._tool = self._plant.GetFrameByName(arm.tcp_frame)
        base = self._plant.GetFrameByName(arm_base_weld(scenario, arm).child.split("::", 1)[1])
        self.X_WO = base.CalcPoseInWorld(self._fk_context)      # robot base in the world
        self._lower = self._plant.GetPositionLowerLimits()
        self._upper = self._plant.GetPositionUpperLimits()
        self._force = arm.gripper.force_limit
        self._robot = self._gripper = self._franky = None
        self.X_T_EE = RigidTransform()   # tcp_frame -> franky's end-effector frame, at connect
        self._lock = threading.Lock()
        self._state: ArmState | None = None
        self._fault: DriverFault | None = None
        self._last_robot_time: int | None = None     # ms, the robot state's stamp
        self._enabled = False
        self._target: RigidTransform | None = None      # newest accepted pose, not yet sent
        self._width: float | None = None                 # newest gripper width, not yet sent
        self._hold = False
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._hand_width = 0.0
        # For bench/bench_hardware.py: the arm loop's start times and each
        # hold's (asked, stopped) times, perf_counter seconds.
        self.loop_starts: collections.deque = collections.deque(maxlen=200_000)
        self.holds: list[tuple[float, float]] = []
        self._hold_asked = 0.0
        self.recoveries: list[str] = []

    # -- lifecycle ---------------------------------------------------------------------
    def connect(self) -> None:
        try:
            import franky
        except ImportError as e:
            raise DriverFault(self.device,
                              f"franky is not installed ({e}); {install_hint('hardware')}")
        self._franky = franky
        realtime = franky.RealtimeConfig.Enforce if self._config.realtime else franky.RealtimeConfig.Ignore
        opened = {}

        def open_connection():
            try:
                opened["robot"] = franky.Robot(self._config.host, realtime_config=realtime,
                                               relative_dynamics_factor=self._config.dynamics_factor)
                opened["gripper"] = franky.Gripper(self._config.host)
                opened["state"] = opened["robot"].state
                opened["width"] = float(opened["gripper"].width)
            except Exception as e:   # franky's NetworkException, IncompatibleVersionException...
                opened["error"] = e
        # libfranka waits without end for a robot another program holds: give up after a while.
        opener = threading.Thread(target=open_connection, daemon=True)
        opener.start()
        opener.join(self.connect_timeout)
        if opener.is_alive():
            raise DriverFault(self.device, f"no connection within {self.connect_timeout:g} s (is "
                                           "another program connected to the robot?)")
        if "error" in opened:
            e = opened["error"]
            raise DriverFault(self.device, f"cannot connect: {type(e).__name__}: {e} (is the robot "
                                           f"on and FCI active at {self._config.host}?)")
        self._robot, self._gripper = opened["robot"], opened["gripper"]
        state, width = opened["state"], opened["width"]
        try:
            if self._robot.has_errors:   # a reflex left over from before: clear it (moves nothing)
                log.warning("%s: the robot reports errors (%s); recovering", self.device,
                            state.current_errors)
                if not self._robot.recover_from_errors():
                    raise DriverFault(self.device, f"the robot reports errors ({state.current_errors}) "
                                                   "and the automatic recovery failed: clear them in Desk")
                state = self._robot.state
        except DriverFault:
            raise
        except Exception as e:
            raise DriverFault(self.device, f"cannot read the robot's error state: {type(e).__name__}: {e}")
        q = np.array(state.q)
        X_OEE = RigidTransform(np.array(state.O_T_EE.matrix))
        # franky commands its end-effector frame (Desk's setting); the scenario's tool frame
        # is fixed to the same flange, so one constant transform relates them.
        self.X_T_EE = self._tool_pose(q).inverse() @ self.X_WO @ X_OEE
        self._state = self._reading(state, width, time.monotonic())
        self._last_robot_time = state.time.to_msec()
        # A gap of 3 loop periods between ticks means the process stood still.
        self._watch = FeedbackWatch(max(0.05, 3 * self.io_period))
        self._watch.heard(time.monotonic())
        self._hand_width = width
        self._stop.clear()
        self._threads = [threading.Thread(target=loop, name=f"franky {self._arm.name} {part}", daemon=True)
                         for loop, part in ((self._loop, "arm"), (self._hand_loop, "hand"))]
        for thread in self._threads:
            thread.start()

    def enable(self) -> None:
        if self._robot is None:
            raise DriverFault(self.device, "enable() before connect()")
        if self._fault is not None:
            # A fault stopped the I/O threads. Enabling again (GUMI's next
            # episode on the same connection) starts over on a fresh one: a
            # fault that persists (robot off, a reflex left) is found there.
            log.warning("%s: reconnecting after: %s", self.device, self._fault)
            self.close()
            with self._lock:
                self._fault = None
                self._target, self._width, self._hold = None, None, False
            self.connect()
        self.recoveries = []          # one automatic reflex recovery per episode
        with self._lock:
            self._enabled = True

    def read(self) -> ArmState:
        state = self._published_state()
        limit = self._limits.state_timeout
        if not self._watch.judged(state.stamp, limit):
            # The loop waits inside franky for a state that does not come.
            raise DriverFault(self.device, f"no robot state for {time.monotonic() - state.stamp:.2f} s "
                                           f"(limit {limit:g} s): the connection to the robot is "
                                           "lost (robot off, cable, network?)")
        return self._published_state()

    def _published_state(self) -> ArmState:
        self._raise_fault()
        with self._lock:
            state = self._state
        if state is None:
            raise DriverFault(self.device, "read() before connect()")
        return state

    def command_pose(self, X_WT: RigidTransform) -> None:
        measured = self._ready()
        safety.check_setpoint(self.device, measured.X_WT, X_WT, self._limits)
        q = self._joint_solution(X_WT, measured.q)
        if q is None:
            raise SetpointRefused(self.device, "no joint solution reaches the setpoint")
        safety.check_joint_targets(self.device, q, self._lower, self._upper, self._limits,
                                   names=self._arm.arm_joints)
        with self._lock:
            self._target, self._hold = RigidTransform(X_WT), False

    def command_gripper(self, width: float) -> None:
        self._ready()
        widest = self._arm.embodiment.gripper_open_width
        if not 0.0 <= width <= widest + 1e-9:
            raise SetpointRefused(self.device, f"gripper width {width:.4f} m is outside [0, {widest:g}] m")
        with self._lock:
            self._width = float(width)

    def hold(self) -> None:
        with self._lock:
            self._target, self._hold = None, True
            self._hold_asked = time.perf_counter()

    def close(self) -> None:
        if self._threads:
            self.hold()
            deadline = time.monotonic() + 1.0
            while self._hold and self._threads[0].is_alive() and time.monotonic() < deadline:
                time.sleep(self.io_period)
            self._stop.set()
            for thread in self._threads:
                thread.join(timeout=2.0)
            self._threads = []
        with self._lock:
            self._enabled = False
        self._robot = self._gripper = None   # franky disconnects when they are released

    def versions(self) -> dict[str, str]:
        out = {"franky-control": _version("franky-control"), "host": self._config.host}
        if self._gripper is not None:
            try:
                out["gripper_server_version"] = str(self._gripper.server_version)
            except Exception:
                pass
        return out

    # -- helpers -----------------------------------------------------------------------
    def clock(self) -> float | None:
        """The robot state's time stamp: libfranka's controller clock, which
        franky-sim advances by its simulation steps (slower under load)."""
        last = self._last_robot_time
        return None if last is None else last / 1000.0

    def _raise_fault(self) -> None:
        if self._fault is not None:
            raise self._fault

    def _ready(self) -> ArmState:
        state = self.read()
        if not self._enabled:
            raise DriverFault(self.device, "a command before enable()")
        return state

    def _tool_pose(self, q: np.ndarray) -> RigidTransform:
        self._plant.SetPositions(self._fk_context, q)
        return self._tool.CalcPoseInWorld(self._fk_context)

    def _joint_solution(self, X_WT: RigidTransform, q_seed: np.ndarray) -> np.ndarray | None:
        """The joints that put the tool at X_WT nearest the measured ones, limits
        not imposed, so a solution past a limit can be refused by name."""
        ik = InverseKinematics(self._plant, self._ik_context, with_joint_limits=False)
        q = ik.q()
        p = X_WT.translation()
        ik.AddPositionConstraint(self._tool, np.zeros(3), self._plant.world_frame(),
                                 p - 5e-4, p + 5e-4)
        ik.AddOrientationConstraint(self._plant.world_frame(), X_WT.rotation(), self._tool,
                                    RotationMatrix(), np.radians(0.5))
        ik.prog().AddQuadraticErrorCost(np.eye(len(q_seed)), q_seed, q)
        ik.prog().SetInitialGuess(q, q_seed)
        result = Solve(ik.prog())
        return result.GetSolution(q) if result.is_success() else None

    def _reading(self, state, width: float, stamp: float) -> ArmState:
        q, v = np.array(state.q), np.array(state.dq)
        # libfranka: [force; torque] at the end effector in the base frame; the port: [torque; force] in the world.
        f = np.array(state.O_F_ext_hat_K)
        R = self.X_WO.rotation().matrix()
        return ArmState(stamp=stamp, q=q, v=v, X_WT=self._tool_pose(q), gripper_width=width,
                        wrench=np.concatenate([R @ f[3:], R @ f[:3]]))

    def _motion_factor(self):
        """franky's velocity factor for one motion, so the tool stays under the
        driver's speed limits (franky multiplies it by the robot's factor)."""
        robot, k = self._robot, self._config.dynamics_factor
        v = min(1.0,
                self._limits.max_tool_speed / (k * robot.translation_velocity_limit.max),
                np.radians(self._limits.max_tool_rotation_speed_deg) / (k * robot.rotation_velocity_limit.max))
        return self._franky.RelativeDynamicsFactor(v, 1.0, 1.0)

    # -- the I/O threads ---------------------------------------------------------------
    def _loop(self) -> None:
        """The arm: state in, motions out, every io_period."""
        franky = self._franky
        moving = False
        while not self._stop.is_set():
            start = time.perf_counter()
            self.loop_starts.append(start)
            try:
                state = self._robot.state
                now = time.monotonic()
                if state.time.to_msec() != self._last_robot_time:
                    self._last_robot_time = state.time.to_msec()
                    self._watch.heard(now)
                elif (silence := self._watch.silence(now)) > self._limits.state_timeout:
                    raise DriverFault(self.device, f"the robot state stopped advancing "
                                                   f"{silence:.2f} s ago: the connection "
                                                   "is lost (robot off, cable, network?)")
                reading = self._reading(state, self._hand_width, now)
                with self._lock:
                    self._state = reading
                    target, self._target = self._target, None
                    hold = self._hold
                if hold:
                    if moving:   # decelerate to a stop along the path, then hold there
                        self._robot.move(franky.CartesianStopMotion(), asynchronous=True)
                        self._robot.join_motion(1.0)
                        moving = False
                    with self._lock:
                        self._hold = False
                        self.holds.append((self._hold_asked, time.perf_counter()))
                elif target is not None:
                    X_OEE = self.X_WO.inverse() @ target @ self.X_T_EE
                    self._robot.move(franky.CartesianMotion(
                        franky.Affine(X_OEE.GetAsMatrix4()), franky.ReferenceType.Absolute,
                        relative_dynamics_factor=self._motion_factor()), asynchronous=True)
                    moving = True
                if moving:
                    try:
                        moving = not self._robot.join_motion(0.0)
                    except franky.ControlException as e:
                        moving = False
                        self._recover(e)
            except Exception as e:
                self._fail(e)
                self._watch.tick_done(time.monotonic())
                break
            self._watch.tick_done(now)
            time.sleep(max(0.0, self.io_period - (time.perf_counter() - start)))

    def _hand_loop(self) -> None:
        """The hand, in a thread of its own: its commands block and its state is
        a separate read, neither of which may hold up the arm's loop."""
        job = None
        while not self._stop.is_set():
            start = time.perf_counter()
            try:
                self._hand_width = float(self._gripper.width)
                if job is not None and job.wait(0.0):
                    job = None
                if job is None:   # franky runs one hand command at a time: the newest waits
                    with self._lock:
                        width, self._width = self._width, None
                    if width is not None:
                        job = self._start_gripper(width, self._hand_width)
            except Exception as e:
                self._fail(e)
                break
            time.sleep(max(0.0, self.io_period - (time.perf_counter() - start)))

    def _fail(self, error: Exception) -> None:
        if self._fault is None:
            self._fault = error if isinstance(error, DriverFault) else DriverFault(
                self.device, f"{type(error).__name__}: {error}")
            log.error("%s", self._fault)
        self._stop.set()

    def _start_gripper(self, width: float, measured: float):
        speed = self._config.gripper_speed
        if width < measured:
            # Close with the scenario's force limit; any object width counts as grasped.
            return self._gripper.grasp_async(width, speed, self._force, epsilon_inner=0.005,
                                             epsilon_outer=self._arm.embodiment.gripper_open_width)
        return self._gripper.move_async(width, speed)

    def _recover(self, error: Exception) -> None:
        """One automatic recovery from a reflex per episode (enable()), then the arm holds."""
        if self.recoveries:
            raise DriverFault(self.device, f"a second reflex ({error}); the first was recovered "
                                           f"({self.recoveries[0]}): stopping")
        log.warning("%s: reflex (%s); recovering once", self.device, error)
        if not self._robot.recover_from_errors():
            raise DriverFault(self.device, f"reflex ({error}) and the automatic recovery failed")
        self.recoveries.append(str(error))


def _version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"
