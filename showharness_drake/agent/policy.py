"""The Policy base class: an observation in, a decision out.

Policies see what a real robot would give them: camera frames, proprioception,
the task instruction and the history of executed units. Only a policy that
sets `privileged = True` (the oracle) is also handed simulator ground truth,
and it gets it explicitly in `Observation.privileged`.
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
from pydrake.math import RigidTransform

from showharness_drake.actions import Action
from showharness_drake.interpreter import StepResult


@dataclasses.dataclass(frozen=True)
class Proprioception:
    ee_pose: RigidTransform          # measured tool pose, motion frame
    ee_setpoint: RigidTransform      # the interpreter's current setpoint
    gripper_width: float             # measured opening (m)
    gripper_closed: bool             # last gripper unit was GRASP
    joint_positions: np.ndarray
    wrench: np.ndarray               # [torque; force] at the tool, contact proxy


@dataclasses.dataclass(frozen=True)
class HistoryEntry:
    step: int
    action: Action
    result: StepResult | None
    moved: tuple[float, float, float] | None = None  # measured tool displacement (m)


@dataclasses.dataclass(frozen=True)
class Observation:
    step: int
    time: float
    task: str                         # the instruction text
    images: dict[str, np.ndarray]     # camera name -> HxWx3 uint8 RGB
    proprio: Proprioception
    history: tuple[HistoryEntry, ...]  # oldest first
    # Simulator ground truth, only for policies with privileged = True:
    # model-scoped body name ('block::block') -> world pose.
    privileged: dict[str, RigidTransform] | None = None
    arm: str = ""                     # the arm this observation's proprio and history are of
    # Depth images of the views the policy names in `depth_views` (others get
    # none): camera name -> HxW float32, metres along the optical axis (inf:
    # beyond the camera's depth range, 0: nearer than it).
    depth: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Decision:
    """One or more units to execute in order (more than one is an open-loop
    chunk), the translation step for them ('fine', 'coarse' or metres), and
    free-form notes that go into the step log."""

    actions: tuple[Action, ...]
    step: str | float = "fine"
    reasoning: str = ""
    info: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if not self.actions:
            raise ValueError("a decision needs at least one action")


class Policy:
    """What the harness asks of a policy. A policy overrides `decide` (and
    `reset` when it keeps episode state); the rest is for the policies that
    have it, and by default does nothing."""

    name: str = ""
    privileged: bool = False
    # The cameras whose depth images the policy reads (Observation.depth): the
    # harness renders depth for these only, and a station without depth refuses it.
    depth_views: tuple[str, ...] = ()
    # The fewest units the task takes from this episode's start, where the
    # policy can tell (the oracle).
    shortest_steps: int | None = None
    # The model-server failure that ended the episode, if one did.
    infrastructure_failure: Exception | None = None

    def reset(self, task: str, seed: int) -> None:
        """Start a new episode."""

    def decide(self, observation: Observation) -> Decision:
        """Choose the next unit(s). Called only by the DecisionSystem; every
        policy defines it (this base class only holds the shared defaults)."""
        raise NotImplementedError(f"{type(self).__name__} does not define decide()")

    def attach_logs(self, call_log, event_log) -> None:
        """Where the policy's model calls and plan changes are logged (the recorder's files)."""

    def stats(self) -> dict | None:
        """The policy's figures for the episode result (model calls, answers, usage)."""
        return None

    def close(self) -> None:
        """Release what the policy holds for its episode (a policy process);
        called when the episode closes, however it ends."""


class JointPolicy(Policy):
    """Drives several arms at once: one decision per arm each step (an arm left
    out of the answer holds still). A two-arm rig needs one; `arms` names the
    arms it drives."""

    arms: tuple[str, ...] = ()

    def decide_joint(self, observations: dict[str, Observation]) -> dict[str, Decision]:
        """`observations` holds the arms still acting (an arm that said DONE is gone).
        Every joint policy defines it."""
        raise NotImplementedError(f"{type(self).__name__} does not define decide_joint()")


def is_joint_policy(policy) -> bool:
    """One that drives several arms at once (`arms`, `reset`, and
    `decide_joint({arm: Observation}) -> {arm: Decision}` over the arms still
    acting; an arm left out of the answer holds still)."""
    return callable(getattr(policy, "decide_joint", None))


def pixel_sha256(image: np.ndarray) -> str:
    """Hash of a frame's raw RGB pixels: the same for the frame a policy was
    sent and the frame the recorder saved, so logs can be matched to frames."""
    return hashlib.sha256(np.ascontiguousarray(image).tobytes()).hexdigest()


class PolicyError(RuntimeError):
    """A policy could not produce a decision (the episode ends, logged)."""


class AwaitingInput(Exception):
    """Raised by `decide` of a policy fed from outside the diagram (a person in
    GUMI, a Gymnasium agent) when no decision is there yet. The DecisionSystem
    then pauses the simulation (AdvanceTo returns, the arm holding its
    setpoint); advancing again asks the policy once more."""
