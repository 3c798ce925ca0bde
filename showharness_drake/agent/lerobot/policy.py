"""`--policy lerobot:PATH`: a LeRobot-trained policy, closed loop, in its own process.

Each decision sends the policy process (process.py, speaking wire.py) the
views it asked for and the measured state, in the LeRobot export's layout
(`observation.state`: tool pose [x y z roll pitch yaw], gripper width, arm
joints, of which a checkpoint's state of 7 takes the first 7; for a joint-space
checkpoint, the arm joints and the width), and turns its action vector into a
continuous Target (targets.py) for one control step, joints as the tool pose
they give: the interpreter's safety projection takes it from there. The
process starts at the episode's reset and ends with the episode (close()); a
failure to start is the first decision's error, so it ends the episode with
its reason rather than the run.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from showharness_drake.agent.lerobot.process import PolicyProcess, PolicyProcessError
from showharness_drake.agent.policy import Decision, Observation, Policy
from showharness_drake.targets import SPACE_EE_DELTA, SPACE_EE_POSE, SPACE_JOINT, SPACES, Target

IMAGE_PREFIX = "observation.images."


@dataclasses.dataclass(frozen=True)
class LeRobotOptions:
    path: str = ""                 # the checkpoint folder (lerobot-train's pretrained_model/)
    python: str = ""               # the interpreter that has lerobot (--lerobot-python)
    server: str = ""               # the server script (default: the packaged server.py)
    call_timeout: float = 10.0     # s a decision may take
    startup_timeout: float = 180.0  # s to import lerobot and load the checkpoint
    max_steps: int = 400           # control steps per episode (40 s at 10 Hz)
    space: str = ""                # override what the action means (else the checkpoint's)
    fps: float = 0.0               # override the control rate (else the checkpoint's, or 10)
    device: str = "cpu"


def default_server() -> str:
    from pathlib import Path
    return str(Path(__file__).with_name("server.py"))


class LeRobotPolicy(Policy):
    name = "lerobot"

    def __init__(self, options: LeRobotOptions, kinematics=None):
        """`kinematics()`: the arm's forward kinematics, q -> tool pose (built
        only for a joint-space policy)."""
        self.options = options
        self._kinematics, self._tool_pose = kinematics, None
        self.control_step_cap = options.max_steps
        self._process: PolicyProcess | None = None
        self._failure: PolicyProcessError | None = None
        self._call_seconds: list[float] = []
        self._rpy = None

    def reset(self, task: str, seed: int) -> None:
        self.close()
        self._failure, self._call_seconds, self._rpy = None, [], None
        o = self.options
        args = ["--device", o.device] + (["--space", o.space] if o.space else []) + (
            ["--fps", str(o.fps)] if o.fps else [])
        try:
            self._process = PolicyProcess(o.python, o.server or default_server(), o.path, args,
                                          startup_timeout=o.startup_timeout,
                                          call_timeout=o.call_timeout)
            ready = self._process.ready
            self.space = ready.get("space") or SPACE_EE_POSE
            if self.space not in SPACES:
                raise PolicyProcessError(f"the policy's action space {self.space!r} is not one of "
                                         f"{', '.join(SPACES)}")
            self.fps = float(ready.get("fps") or 10.0)
            if not (math.isfinite(self.fps) and 0.5 <= self.fps <= 100):
                raise PolicyProcessError(f"the policy's control rate {self.fps!r} Hz is not "
                                         "between 0.5 and 100")
            self.images = [str(n) for n in ready.get("images", [])]
            if self.space == SPACE_JOINT and self._tool_pose is None:
                if self._kinematics is None:
                    raise PolicyProcessError("a joint-space policy needs the arm's kinematics")
                self._tool_pose = self._kinematics()
            self._process.call({"type": "reset", "task": task, "seed": seed}, expect="ok")
        except PolicyProcessError as e:
            self.close()
            self._failure = e

    def decide(self, observation: Observation) -> Decision:
        if self._failure is not None:
            raise self._failure
        p = observation.proprio
        rpy = RollPitchYaw(p.ee_pose.rotation()).vector()
        if self._rpy is not None:   # unwrapped along the episode, as the export's states are
            rpy = self._rpy + (rpy - self._rpy + np.pi) % (2 * np.pi) - np.pi
        self._rpy = rpy
        if self.space == SPACE_JOINT:   # the joint export's state
            state = [*p.joint_positions, p.gripper_width]
        else:
            state = [*p.ee_pose.translation(), *rpy, p.gripper_width, *p.joint_positions]
        blobs = {}
        for name in self.images:
            view = name[len(IMAGE_PREFIX):] if name.startswith(IMAGE_PREFIX) else name
            if view not in observation.images:
                raise PolicyProcessError(f"the policy wants the view {view!r}; this scenario has "
                                         f"{sorted(observation.images)}")
            frame = np.ascontiguousarray(observation.images[view], dtype=np.uint8)
            blobs[name] = (frame.tobytes(), frame.shape, "uint8")
        start = time.perf_counter()
        answer, _ = self._process.call(
            {"type": "observe", "step": observation.step, "task": observation.task,
             "state": [float(v) for v in state]}, blobs, expect="action")
        self._call_seconds.append(time.perf_counter() - start)
        target = self._target(answer.get("action"), p.ee_setpoint, len(p.joint_positions))
        return Decision((target,), info={"target": target.to_dict()})

    def _target(self, action, setpoint: RigidTransform, n_joints: int) -> Target:
        size, what = ((n_joints + 1, f"{n_joints} joint positions") if self.space == SPACE_JOINT
                      else (7, "6 pose values"))
        if (not isinstance(action, list) or len(action) != size
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in action)):
            self.close()
            raise PolicyProcessError(f"the policy process answered the action {str(action)[:200]}, "
                                     f"not {size} numbers ({self.space}: {what} and the "
                                     "gripper width)")
        values = [float(v) for v in action]
        if self.space == SPACE_JOINT:
            # Where those joints put the tool: the station takes tool poses, and
            # its IK picks the joints (a 7-joint arm may hold the pose another way).
            if np.all(np.isfinite(values[:-1])):
                X = self._tool_pose(values[:-1])
                position, rpy = X.translation(), RollPitchYaw(X.rotation()).vector()
            else:       # not finite: the projection blocks it and says so
                position = rpy = [math.nan] * 3
        elif self.space == SPACE_EE_DELTA:
            # The export's delta (docs/datasets.md): next minus now, the turn a rotation
            # vector in world axes; laid on the setpoint, so the steps add up as commanded.
            position = setpoint.translation() + values[:3]
            turn = np.asarray(values[3:6])
            angle = float(np.linalg.norm(turn)) if np.all(np.isfinite(turn)) else 0.0
            R = RotationMatrix(AngleAxis(angle, turn / angle)) if angle > 1e-12 else RotationMatrix()
            rpy = RollPitchYaw(R @ setpoint.rotation()).vector()
            if not np.all(np.isfinite(turn)):
                rpy = turn      # not finite: the projection blocks it and says so
        else:
            position, rpy = values[:3], values[3:6]
        return Target(tuple(map(float, position)), tuple(map(float, rpy)), values[-1],
                      period=1.0 / self.fps, space=self.space, raw=tuple(values))

    def stats(self) -> dict | None:
        calls = self._call_seconds
        return {"policy_calls": len(calls),
                "ms_per_call": round(1000 * sum(calls) / len(calls), 2) if calls else None}

    def close(self) -> None:
        if self._process is not None:
            self._process.close()
            self._process = None
