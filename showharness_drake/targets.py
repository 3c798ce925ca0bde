"""A continuous end-effector target: what a learned low-level policy (a
LeRobot-trained VLA baseline, agent/lerobot/) sends instead of a unit.

The DecisionSystem issues one per control step (`period` seconds, e.g.
0.1 s at 10 Hz) and closes the step when the period is over, not when the
tool settles; the SemanticInterpreter passes it through the same safety
projection as the units (interpreter.project_target). It carries what the
policy answered, so the step row can show the commanded target next to the
applied one. It answers the few questions the DecisionSystem asks of a unit
(kind, token, is_move...) so both share one control path.
"""

from __future__ import annotations

import dataclasses

TARGET_TOKEN = "TARGET"
KIND_TARGET = "target"

# What the policy's action vector means (the export's --action choices).
SPACE_EE_POSE = "ee_pose"     # [x y z roll pitch yaw, gripper width]: the tool pose, world frame
SPACE_EE_DELTA = "ee_delta"   # [dx dy dz, rotation vector drx dry drz (world axes), gripper width]: from the setpoint
# [q_1 .. q_J, gripper width]: the arm's joints, sent on as the tool pose they give
# (forward kinematics), so the one projection keeps them in the box.
SPACE_JOINT = "joint"
SPACES = (SPACE_EE_POSE, SPACE_EE_DELTA, SPACE_JOINT)


@dataclasses.dataclass(frozen=True)
class Target:
    position: tuple[float, float, float]   # commanded tool position (m, world)
    rpy: tuple[float, float, float]        # commanded tool orientation (rad, roll pitch yaw)
    gripper_width: float                   # commanded finger opening (m)
    period: float                          # s the step lasts (one control step)
    space: str = SPACE_EE_POSE             # what the policy answered in
    raw: tuple[float, ...] = ()            # the policy's action vector as answered

    token = TARGET_TOKEN
    kind = KIND_TARGET
    unit = None                            # no unit: never DONE, GRASP or RELEASE
    axis = None
    is_move = is_rotation = is_gripper = is_composite = False
    is_target = True

    def to_dict(self) -> dict:
        return {"space": self.space, "raw": list(self.raw), "position": list(self.position),
                "rpy": list(self.rpy), "gripper_width": self.gripper_width,
                "period": self.period}


def is_target(action) -> bool:
    return isinstance(action, Target)
