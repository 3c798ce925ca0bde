"""Object-to-receptacle tasks: put one object on or in one receptacle, both
drawn apart in the pick-and-place region; and the paper's cross-task set
built from them."""

from __future__ import annotations

from typing import Callable

import numpy as np
from pydrake.math import RigidTransform

from showharness_drake.tasks.catalogue import OBJECTS, RECEPTACLES
from showharness_drake.tasks.layout import PLACEMENT_REGION, goal_for, resting_pose
from showharness_drake.tasks.predicates import gripper_released_and_clear, resting_in
from showharness_drake.tasks.task_types import (
    MAX_PLACEMENT_TRIES, PlacementRegion, TaskSpec, WorldState)


# A ball let go just above a plate still rolls on its flat at 3-4 cm/s a
# second later (over the 3 cm/s "at rest" bound), then stops on it: measured
# on the Piper's tennis_ball_to_plate trials 1 and 6 of cross_embodiment,
# both resting on the plate at 3 s. Objects that roll are judged after this.
ROLLING_SETTLE_TIME = 3.0   # s
# A ball let go 1-2.6 cm above a plate (the release cell on a 2 cm lattice)
# bounces and rolls over its low rim and off (Franka tennis_ball_to_plate,
# cross_task trials 3 and 5): on a receptacle with a rim lower than this it
# is set down instead, let go touching the surface (oracle.py, MAX_PRESS).
ROLLING_RIM = 0.02          # m
ROLLING_SET_DOWN = 0.0      # m: its bottom on the surface


def pick_place_task(obj_name: str, receptacle_name: str, held_out: bool = False, *,
                    name: str | None = None, instruction: str | None = None,
                    yaw_deg: float | None = None, embodiment_overrides: dict | None = None,
                    max_steps: int | None = None, align_held_object: bool = False,
                    place_clearance: float | None = None,
                    success: Callable[[WorldState], bool] | None = None,
                    needs_rotation: bool = False) -> TaskSpec:
    """Put `obj_name` on or in `receptacle_name`. `yaw_deg` fixes the object's
    yaw (else it is drawn in +-45 deg); `embodiment_overrides` e.g. sets the
    step sizes the task is played with; `success` replaces "resting on the
    receptacle, gripper released and clear"."""
    obj, rec = OBJECTS[obj_name], RECEPTACLES[receptacle_name]
    gap = obj.footprint + rec.footprint + 0.03

    def placement(rng: np.random.Generator, region: PlacementRegion | None = None):
        region = region or PLACEMENT_REGION
        for _ in range(MAX_PLACEMENT_TRIES):
            a, b = region.sample(rng), region.sample(rng)
            if np.linalg.norm(a - b) >= gap:
                break
        else:
            raise ValueError(f"cannot place {obj.name} and {rec.name} {gap:.2f} m apart in {region}")
        yaw = rng.uniform(-np.pi / 4, np.pi / 4) if yaw_deg is None else np.radians(yaw_deg)
        return {obj.body: resting_pose(obj, a, yaw),
                rec.body: RigidTransform([*b, rec.rest_height + 1e-4])}

    def resting_on_it(state: WorldState) -> bool:
        return resting_in(state, obj, rec) and gripper_released_and_clear(state, obj)

    return TaskSpec(
        name=name or f"{obj.name}_to_{rec.name}",
        instruction=instruction or (f"Pick up {obj.description} and put it "
                                    f"{'in' if rec.rim > 0.02 else 'on'} {rec.description}."),
        models={obj.name: obj.file, rec.name: rec.file},
        bodies=(obj.body, rec.body), sample_placement=placement,
        success=success or resting_on_it,
        goal=goal_for(obj, rec, align_held_object=align_held_object,
                      place_clearance=(ROLLING_SET_DOWN if place_clearance is None and obj.trait == "rolls"
                                       and rec.rim < ROLLING_RIM else place_clearance)),
        held_out=held_out, embodiment_overrides=dict(embodiment_overrides or {}),
        max_steps=max_steps, needs_rotation=needs_rotation,
        done_settle_time=ROLLING_SETTLE_TIME if obj.trait == "rolls" else None)


# The paper's cross-task set: five objects x {plate, bowl}; the teddy bear and
# the chess piece are held out of fine-tuning demonstrations.
CROSS_TASK_OBJECTS = ("block", "banana", "tennis_ball", "teddy_bear", "chess_piece")
HELD_OUT_OBJECTS = ("teddy_bear", "chess_piece")


def cross_task_tasks() -> dict[str, TaskSpec]:
    """Each cross-task object on the plate and in the bowl."""
    tasks = {}
    for obj in CROSS_TASK_OBJECTS:
        for rec in ("plate", "bowl"):
            task = pick_place_task(obj, rec, held_out=obj in HELD_OUT_OBJECTS)
            tasks[task.name] = task
    return tasks
