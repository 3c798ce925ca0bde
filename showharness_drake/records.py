"""The rows and outcomes of an episode, as the agent produces them and the
episode files hold them.

    StepRecord      one executed unit, as DecisionSystem closes it (a steps.jsonl row)
    EpisodeOutcome  why and when an episode ended (END_* reasons)
    EpisodeListener the hooks DecisionSystem calls: the recorder is one
    RecordedStep    a steps.jsonl row read back (data/episodes.py), typed

A low module (no Drake, no file access) so the agent, the recorder and the
reader share the types without importing one another.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

    from showharness_drake.interpreter import StepResult

END_DONE = "done"
END_SUCCESS = "success"
END_STEP_CAP = "step_cap"
END_POLICY_ERROR = "policy_error"


@dataclasses.dataclass(frozen=True)
class StepRecord:
    """One executed unit, as it goes into steps.jsonl."""

    step: int
    token: str
    kind: str
    step_size: float
    source: str                     # "policy" or "chunk" (queued open-loop unit)
    time: float                     # sim time the unit was issued
    ee_pose: tuple                  # measured [x y z roll pitch yaw] at decision
    gripper_width: float            # measured at decision
    decision_wall_time: float       # s the policy took (0 for a queued unit)
    reasoning: str = ""
    info: dict = dataclasses.field(default_factory=dict)
    arm: str = ""                   # which arm executed it
    joint_positions: tuple = ()     # measured arm joint positions at decision (rad)
    # Filled when the unit has settled:
    result: StepResult | None = None
    settle_time: float | None = None
    timed_out: bool = False
    ee_pose_after: tuple | None = None
    gripper_width_after: float | None = None
    # The interpreter's setpoint once it grounded the unit [x y z roll pitch
    # yaw]: the low-level target a continuous-action learner trains on.
    ee_target: tuple | None = None
    # Multi-arm rigs: arm-arm collisions that began during the unit (filled by
    # the episode, which has the privileged contact monitor).
    collisions: int | None = None

    def to_dict(self) -> dict:
        row = dataclasses.asdict(self)
        row["result"] = self.result.to_dict() if self.result else None
        if self.result:
            row["status"] = self.result.status
            row["blocked"] = self.result.blocked
            row["clipped"] = self.result.clipped
            row["reason"] = self.result.reason
        return row


@dataclasses.dataclass(frozen=True)
class EpisodeOutcome:
    reason: str          # END_*
    success: bool
    steps: int
    time: float
    detail: str = ""


class EpisodeListener:
    """Hooks for recording; the default does nothing."""

    def on_decision(self, record: StepRecord, frames: dict[str, np.ndarray]) -> None: ...
    def on_step_end(self, record: StepRecord) -> None: ...
    def on_episode_end(self, outcome: EpisodeOutcome, frames: dict[str, np.ndarray]) -> None: ...
    # The dense record's samples (--record-rate; data/dense.py): time, {arm: ArmSample}, frames.
    def on_sample(self, time: float, arms: dict, frames: dict[str, np.ndarray]) -> None: ...


@dataclasses.dataclass(frozen=True)
class RecordedStep:
    """A steps.jsonl row read back: StepRecord's fields as written (the
    interpreter's result as its dict), the frame files, and any other fields
    in `extra`. Rows from imports or older runs may lack the optional ones."""

    token: str
    kind: str
    ee_pose: tuple
    gripper_width: float
    frames: dict                    # view: path inside the episode folder
    step: int | None = None
    step_size: float | None = None
    source: str = ""
    time: float | None = None
    decision_wall_time: float | None = None
    reasoning: str = ""
    info: dict = dataclasses.field(default_factory=dict)
    arm: str = ""
    joint_positions: tuple = ()
    result: dict | None = None
    settle_time: float | None = None
    timed_out: bool = False
    ee_pose_after: tuple | None = None
    gripper_width_after: float | None = None
    ee_target: tuple | None = None
    collisions: int | None = None
    status: str | None = None       # the result's, repeated at the top of the row
    blocked: bool | None = None
    clipped: bool | None = None
    reason: str | None = None
    frame_pixel_sha256: dict = dataclasses.field(default_factory=dict)
    extra: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def from_row(cls, row: dict) -> RecordedStep:
        """`row` as the reader checked it (data/episode_files.check_row)."""
        fields = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        # A null keeps the field's default, as a missing field does.
        known = {k: v for k, v in row.items() if k in fields and v is not None}
        for name in _TUPLES:
            if name in known:
                known[name] = tuple(known[name])
        return cls(**known, extra={k: v for k, v in row.items() if k not in fields})


_TUPLES = ("ee_pose", "joint_positions", "ee_pose_after", "ee_target")
