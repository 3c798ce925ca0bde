"""What a task is made of: the spec, the pick-and-place goal an oracle plays,
the ground truth a success predicate reads, and the region a placement
sampler draws from.

A task names the models it needs, how to place them (a seeded sampler), the
instruction a policy is given, a success predicate over simulator ground
truth, a step cap, and the pick-and-place goal an oracle can play, or for
multi-object tasks a plan that names the next goal from the scene.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np
from pydrake.math import RigidTransform


@dataclasses.dataclass(frozen=True)
class PickPlaceGoal:
    """What a scripted expert needs to know about one pick-and-place: which
    object, where it goes (a spot on a receptacle, or on the table), and what
    else stands on the table that the hand and the load must clear."""

    object_body: str            # model-scoped body name, e.g. 'block::block'
    target_body: str | None     # None: a spot on the table
    grasp_point: tuple[float, float, float]  # where the finger pads close, object frame (m)
    object_centre: tuple[float, float, float]  # object frame (m)
    object_half_height: float   # centre to bottom (and top) resting upright (m)
    target_surface: float       # height of the receptacle's support surface above its frame
    target_rim: float           # rim height above the support surface
    grasp_axis: str = "x"       # object axis the fingers close along
    grasp_symmetry_deg: float = 90.0  # yaw symmetry of that grasp (0: round, any yaw)
    # The spot: (x, y) in the target body's frame, or in the world when
    # target_body is None.
    target_offset: tuple[float, float] = (0.0, 0.0)
    # Put the *held object* (not the hand) over the spot: for insertion,
    # where the object sits between the fingers matters.
    align_held_object: bool = False
    # (body, height of its top above its frame origin): sideways moves keep
    # the fingertips, and any load, above these.
    obstacles: tuple[tuple[str, float], ...] = ()
    # None: let go with the held object's bottom about 1 cm above the support
    # surface. Given: set it down, letting go at the first lattice height
    # below this clearance (the hand presses a few mm): a peg must not drop.
    place_clearance: float | None = None
    # Given: no place at all. Lift the object this far (m) straight up from
    # the grasp and keep holding it (a task judged in the hand).
    hold_lift: float | None = None
    # Radius the object covers on the table (m): how far a grasp must be off
    # to close beside it (injected missed grasps, agent/policies/injected_failures.py).
    object_footprint: float = 0.03
    # Given: the clear floor's radius (m) of the target (a bowl's inner
    # wall). The oracle lets go over the lattice cell where the held object
    # and the opened fingers stay inside it and farthest from the
    # `clear_of` bodies (objects set in the target before this one), or
    # with none, nearest the spot (agent/policies/oracle_place.py):
    # a hand on a 2 cm lattice misses a spot by up to a centimetre a side,
    # and two objects that share a bowl need the room.
    room: float | None = None
    clear_of: tuple[tuple[str, tuple[float, float, float]], ...] = ()   # (body, its centre)

    def spot(self, poses: dict[str, RigidTransform]) -> np.ndarray:
        """Where the object goes: world (x, y) and the support surface's height."""
        x, y = self.target_offset
        if self.target_body is None:
            return np.array([x, y, self.target_surface])
        X = poses[self.target_body]
        p = X @ np.array([x, y, 0.0])
        return np.array([p[0], p[1], X.translation()[2] + self.target_surface])


# (poses of every body, goals already played) -> the next goal, or None when done
GoalPlan = Callable[[dict[str, RigidTransform], tuple[PickPlaceGoal, ...]], "PickPlaceGoal | None"]


@dataclasses.dataclass(frozen=True)
class HandState:
    tcp: RigidTransform
    gripper_width: float
    gripper_open_width: float


@dataclasses.dataclass(frozen=True)
class WorldState:
    """What a success predicate may look at (all ground truth). `tcp` and the
    gripper fields are the first arm's; `hands` has every arm's."""

    poses: dict[str, RigidTransform]              # model-scoped body name -> pose
    speeds: dict[str, float]                      # body name -> linear speed (m/s)
    tcp: RigidTransform
    gripper_width: float
    gripper_open_width: float
    # Bodies in the order they were first put away (tasks with `arrivals`).
    arrivals: tuple[str, ...] = ()
    hands: dict[str, HandState] = dataclasses.field(default_factory=dict)


MAX_PLACEMENT_TRIES = 10_000  # rejection sampling gives up with a clear error after this


@dataclasses.dataclass(frozen=True)
class PlacementRegion:
    """Where objects go: the rectangle lo..hi (x, y), or the ring of it between
    `inner` and `outer`, as fractions of its half-extent about its centre."""

    lo: np.ndarray
    hi: np.ndarray
    inner: float = 0.0
    outer: float = 1.0

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        centre, half = (self.lo + self.hi) / 2, (self.hi - self.lo) / 2
        for _ in range(MAX_PLACEMENT_TRIES):
            u = rng.uniform(-self.outer, self.outer, 2)
            if np.max(np.abs(u)) >= self.inner:
                return centre + u * half
        raise ValueError(f"placement region {self} has (almost) no area to sample from")


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    name: str
    instruction: str
    models: dict[str, str]            # model instance name -> model file the task needs
    bodies: tuple[str, ...]           # bodies the success predicate reads
    # (rng, region or None for the task's own) -> body name -> pose
    sample_placement: Callable[[np.random.Generator, "PlacementRegion | None"],
                               dict[str, RigidTransform]]
    success: Callable[[WorldState], bool]
    goal: PickPlaceGoal | None = None
    max_steps: int | None = None      # None: the scenario's decision.max_steps (50)
    held_out: bool = False            # never shown in fine-tuning demonstrations
    # Embodiment fields the task sets, e.g. a 1 cm step for fine-grained work.
    embodiment_overrides: dict = dataclasses.field(default_factory=dict)
    # Several pick-and-places: what to do next given the scene (replaces `goal`).
    plan: GoalPlan | None = None
    # For order-sensitive tasks: the bodies put away in this state; the
    # success monitor records the order they first appear in.
    arrivals: Callable[[WorldState], set[str]] | None = None
    # The object has to be turned to: a VLM is offered ROTATE units.
    needs_rotation: bool = False
    # Laid out by its own rule: no workspace-shift conditions.
    fixed_layout: bool = False
    # Two-arm tasks: each arm's own plan (arm name -> plan), and which arm
    # must have finished before another starts (a handover: the giver first).
    # An arm's plan may also be a PullAndHoldGoal: the other arm starts once it holds.
    arm_plans: dict[str, GoalPlan] | None = None
    arm_waits_for: dict[str, str] = dataclasses.field(default_factory=dict)
    # Seconds the scene gets after DONE before success is judged, at least
    # (None: the scenario's decision.done_settle_time).
    done_settle_time: float | None = None
    # (the trial's placement) -> world points around the target: the
    # target_bbox condition's cue boxes them in the reference view.
    cue_box: Callable[[dict[str, RigidTransform]], np.ndarray] | None = None

    def step_cap(self, scenario_cap: int) -> int:
        return self.max_steps if self.max_steps is not None else scenario_cap

    def settle_time(self, scenario_settle: float) -> float:
        return max(self.done_settle_time or 0.0, scenario_settle)

    @property
    def playable(self) -> bool:
        """A scripted expert can play it."""
        return self.goal is not None or self.plan is not None or self.arm_plans is not None

    @property
    def arms(self) -> tuple[str, ...] | None:
        """The arms a two-arm task is written for (None: any one arm)."""
        return tuple(self.arm_plans) if self.arm_plans is not None else None

    def next_goal(self, poses: dict[str, RigidTransform],
                  done: tuple[PickPlaceGoal, ...]) -> PickPlaceGoal | None:
        if self.plan is not None:
            return self.plan(poses, done)
        return None if done or self.goal is None else self.goal


@dataclasses.dataclass(frozen=True)
class PullAndHoldGoal:
    """An arm's part in a task with a drawer: grasp a handle (`grasp` says
    where, as for a pick), pull it by `pull` (world x, y in m) at the grasp
    height, and hold it there until the arm `hold_for` has said DONE; then let
    go and rise clear of `release_top` (the height of what the handle is on, in
    the grasped body's frame). The arm that waits for this one starts once
    the handle is held."""

    grasp: PickPlaceGoal
    pull: tuple[float, float]
    hold_for: str
    release_top: float
