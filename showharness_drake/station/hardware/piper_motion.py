"""The Piper driver's joint-space motion, apart from the SDK and its thread:
the tool pose of the arm's control plant at joint angles, the step one
stream period takes toward the goal (the joint-speed cap, then the tool's
linear and angular speed caps), and joint velocities from the feedback.
Angles are in the scenario's `arm_joints` order, radians."""

from __future__ import annotations

import collections

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis

import showharness_drake.station.hardware.safety as safety

VELOCITY_WINDOW = 0.02       # s of joint readings a velocity is taken over


class PiperKinematics:
    """The control plant's tool pose (its own plant context: one thread's)."""

    def __init__(self, plant, tool_frame: str, plant_index: np.ndarray):
        self._plant, self._index = plant, plant_index
        self._context = plant.CreateDefaultContext()
        self._tool = plant.GetFrameByName(tool_frame)

    def to_plant(self, q) -> np.ndarray:
        q_plant = np.empty(len(self._index))
        q_plant[self._index] = q
        return q_plant

    def tool_pose(self, q):
        self._plant.SetPositions(self._context, self.to_plant(q))
        return self._tool.CalcPoseInWorld(self._context)

    def step(self, q_from: np.ndarray, q_goal: np.ndarray, period: float, limits) -> np.ndarray:
        """One period toward the goal: the joint-speed cap, then the tool's
        linear and angular speed caps, scaling the whole joint step."""
        q_next = safety.step_joints_toward(q_from, q_goal, period, limits)
        if np.array_equal(q_next, q_from):
            return q_next
        X_from, X_next = self.tool_pose(q_from), self.tool_pose(q_next)
        distance = np.linalg.norm(X_next.translation() - X_from.translation())
        turn = AngleAxis((X_from.rotation().inverse() @ X_next.rotation()).matrix()).angle()
        scale = 1.0
        if distance > 0:
            scale = min(scale, limits.max_tool_speed * period / distance)
        if turn > 0:
            scale = min(scale, np.radians(limits.max_tool_rotation_speed_deg) * period / turn)
        return q_from + (q_next - q_from) * scale


class JointVelocity:
    """Joint velocities over the readings of the last VELOCITY_WINDOW: one
    frame period apart, a reading that repeats the last (a late frame) or
    half-updated joints (three frames per reading) would read as a stop."""

    def __init__(self, joints: int):
        self._joints = joints
        self._history: collections.deque = collections.deque()   # (stamp, q)

    def add(self, stamp: float, q: np.ndarray) -> np.ndarray:
        history = self._history
        history.append((stamp, q))
        while len(history) > 2 and stamp - history[1][0] >= VELOCITY_WINDOW:
            history.popleft()
        t_old, q_old = history[0]
        return (q - q_old) / (stamp - t_old) if stamp - t_old > 1e-3 else np.zeros(self._joints)
