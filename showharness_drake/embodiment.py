"""EmbodimentSpec: how semantic units become motion on one robot.

Everything the interpreter g_E needs and nothing about controllers: R_E, the
step sizes, the safe workspace and per-step limits, the gripper widths, and
the hand geometry the grasp-planning policies need. Each arm of a scenario
carries its own.
Loaded from YAML, as part of a scenario, with yaml_load_typed.
"""


import dataclasses
import math

import numpy as np

from showharness_drake.config_errors import ConfigError, check_range


MAX_STEP = 0.2        # m, any translation step or per-step limit
# m, any workspace corner coordinate: no supported arm reaches 1 m (Panda
# 0.855 m, Piper 0.626 m), with room for a base placed off the origin.
MAX_WORKSPACE = 2.0


@dataclasses.dataclass
class WorkspaceBox:
    """Axis-aligned box in the motion frame that the setpoint may not leave (m)."""

    min: list[float] = dataclasses.field(default_factory=lambda: [0.20, -0.40, 0.0])
    max: list[float] = dataclasses.field(default_factory=lambda: [0.80, 0.40, 0.60])


@dataclasses.dataclass
class HandGeometry:
    """What a policy planning grasps needs to know of the hand, relative to the
    tool centre point (TCP) along the approach axis (m)."""

    pad_below_tcp: float = 0.0        # finger pad centres sit this far past the TCP
    fingertip_below_tcp: float = 0.0  # lowest finger point below the TCP

    def validate(self) -> None:
        if not 0.0 <= self.pad_below_tcp <= self.fingertip_below_tcp:
            raise ConfigError("hand", "needs 0 <= pad_below_tcp <= fingertip_below_tcp")


@dataclasses.dataclass
class EmbodimentSpec:
    name: str = ""
    # R_E as rows of a 3x3 matrix. Its columns are the motion-frame directions
    # of semantic forward, left and up, which are read off the reference view
    # as in the paper's prompts: forward = toward the image bottom (the
    # viewer), left = image left, up = up. For the default agent view, which
    # faces the robot, that is forward +x (away from the base), left -y.
    # That frame is mirror-imaged, so R_E may be a reflection (det -1).
    semantic_to_motion: list[list[float]] = dataclasses.field(
        default_factory=lambda: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    fine_step: float = 0.02
    coarse_step: float = 0.04
    rotation_step_deg: float = 15.0
    # Semantic axes (x forward, y left, z up) the hand can turn about; a VLM
    # is offered ROTATE_CW / ROTATE_CCW about these when a task needs rotation.
    rotation_axes: list[str] = dataclasses.field(default_factory=lambda: ["x", "y", "z"])
    workspace: WorkspaceBox = dataclasses.field(default_factory=WorkspaceBox)
    # Lowest allowed setpoint height (m, motion frame): keeps the fingertips
    # off the table even when the workspace box reaches lower.
    table_floor: float = 0.01
    max_translation_per_step: float = 0.06
    max_rotation_per_step_deg: float = 30.0
    # The approach axis may not tilt further than this from its initial
    # direction: keeps the hand from turning up into the arm.
    max_tilt_deg: float = 75.0
    gripper_open_width: float = 0.08
    gripper_closed_width: float = 0.0
    # Composite diagonals (MV_FWD+MV_LEFT: two orthogonal translations in one
    # unit). Off by default, as in the paper's interface; the Sec. 5.3
    # action-composition study turns them on through the interpreter alone.
    composite_moves: bool = False
    hand: HandGeometry = dataclasses.field(default_factory=HandGeometry)
    # Check every unit's pose with inverse kinematics and block one the arm
    # cannot take (a 6-joint arm cannot follow every pose inside its box).
    check_reach: bool = False
    # The most any joint may turn in one unit (deg), on an arm that solves IK
    # per unit: a solution further from the held joints is another branch (a
    # wrist flip) and the unit is blocked (station/unit_motion.py).
    max_joint_step_deg: float = 60.0

    def __post_init__(self):
        self.validate()

    @property
    def R_E(self) -> np.ndarray:
        return np.asarray(self.semantic_to_motion, dtype=float)

    def validate(self) -> None:
        R = np.asarray(self.semantic_to_motion, dtype=float)
        if R.shape != (3, 3):
            raise ConfigError("embodiment.semantic_to_motion", f"must be 3x3, got shape {R.shape}")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise ConfigError("embodiment.semantic_to_motion",
                              "must be orthonormal (a rotation, or a rotation with a mirror)")
        # A unit is a bounded step of a few cm: 20 cm is a third of the Piper's reach.
        for name in ("fine_step", "coarse_step", "max_translation_per_step"):
            check_range(f"embodiment.{name}", getattr(self, name), above=0, at_most=MAX_STEP)
        for name in ("rotation_step_deg", "max_rotation_per_step_deg"):
            check_range(f"embodiment.{name}", getattr(self, name), above=0, at_most=180)
        check_range("embodiment.max_joint_step_deg", self.max_joint_step_deg, above=0, at_most=360)
        check_range("embodiment.max_tilt_deg", self.max_tilt_deg, at_least=0, at_most=180)
        axes = list(self.rotation_axes)
        if not axes or len(set(axes)) != len(axes) or not set(axes) <= {"x", "y", "z"}:
            raise ConfigError("embodiment.rotation_axes",
                              f"must be distinct axes out of x, y, z, got {axes}")
        lo, hi = np.asarray(self.workspace.min, float), np.asarray(self.workspace.max, float)
        if lo.shape != (3,) or hi.shape != (3,):
            raise ConfigError("embodiment.workspace", "min and max must be 3-vectors")
        for name, corner in (("min", lo), ("max", hi)):
            for i, value in enumerate(corner):
                check_range(f"embodiment.workspace.{name}[{i}]", value,
                            at_least=-MAX_WORKSPACE, at_most=MAX_WORKSPACE)
        if np.any(lo >= hi):
            raise ConfigError("embodiment.workspace", f"min {lo.tolist()} must be below max "
                                                      f"{hi.tolist()} on every axis")
        check_range("embodiment.table_floor", self.table_floor, below=hi[2])
        check_range("embodiment.gripper_closed_width", self.gripper_closed_width, at_least=0)
        check_range("embodiment.gripper_open_width", self.gripper_open_width,
                    above=self.gripper_closed_width)
        self.hand.validate()

    def workspace_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.asarray(self.workspace.min, dtype=float).copy()
        hi = np.asarray(self.workspace.max, dtype=float)
        lo[2] = max(lo[2], self.table_floor)
        return lo, hi

    def step_for(self, size: str | float) -> float:
        """'fine' / 'coarse' or an explicit length in metres."""
        size = parse_step(size)
        if size == "fine":
            return self.fine_step
        if size == "coarse":
            return self.coarse_step
        return size


def parse_step(size: str | float) -> str | float:
    """A step as a policy or a token gives it: 'fine', 'coarse' or a finite,
    positive number (ValueError otherwise, before it can reach a setpoint)."""
    if size in ("fine", "coarse"):
        return size
    try:
        value = float(size)
    except (TypeError, ValueError):
        raise ValueError(f"step {size!r} must be 'fine', 'coarse' or a length in metres") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"step size must be a finite positive number, got {size!r}")
    return value

