"""Where a task's objects start and where they go: the pick-and-place
region, an object resting upright on a surface, the goal for putting one
object at a spot, and the helpers of tasks laid out by their own rule
(shared by the capability tasks and the two-arm tasks)."""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.tasks.catalogue import ObjectInfo, ReceptacleInfo
from showharness_drake.tasks.task_types import GoalPlan, PickPlaceGoal, PlacementRegion

# Where a pick-and-place task draws its object and receptacle from.
PLACEMENT_REGION = PlacementRegion(np.array([0.40, -0.22]), np.array([0.65, 0.22]))


def goal_for(obj: ObjectInfo, target: ReceptacleInfo | None, *, spot=(0.0, 0.0),
             align_held_object: bool = False, obstacles=(),
             place_clearance: float | None = None, room: float | None = None,
             clear_of=()) -> PickPlaceGoal:
    """Put `obj` at `spot` on `target` (or on the table, spot in the world);
    `obstacles` are the other objects and receptacles standing around;
    `room` and `clear_of` (objects) as PickPlaceGoal has them."""
    return PickPlaceGoal(
        object_body=obj.body, target_body=target.body if target else None,
        grasp_point=obj.grasp_point, object_centre=obj.centre,
        object_half_height=obj.half_height,
        target_surface=target.surface if target else 0.0, target_rim=target.rim if target else 0.0,
        grasp_axis=obj.grasp_axis, grasp_symmetry_deg=obj.grasp_symmetry_deg,
        target_offset=tuple(map(float, spot)), align_held_object=align_held_object,
        obstacles=tuple((o.body, o.top) for o in obstacles), place_clearance=place_clearance,
        object_footprint=obj.footprint, room=room,
        clear_of=tuple((o.body, o.centre) for o in clear_of))


def resting_pose(obj: ObjectInfo, xy, yaw: float = 0.0, support: float = 0.0) -> RigidTransform:
    """`obj` standing upright on a surface at height `support`, centred on xy."""
    return RigidTransform(RollPitchYaw(0, 0, yaw),
                          [xy[0], xy[1], support + obj.half_height - obj.centre[2] + 1e-4])


def fixed_layout_check(task: str):
    """A check for scenes laid out by their own rule: they have no
    workspace-shift variant."""
    def check(region: PlacementRegion | None):
        if region is not None:
            raise ValueError(f"task {task!r} has a fixed layout: it has no workspace-shift variant")
    return check


def fixed_sequence(goals: tuple[PickPlaceGoal, ...]) -> GoalPlan:
    return lambda poses, done: goals[len(done)] if len(done) < len(goals) else None
