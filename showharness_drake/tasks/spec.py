"""Declarative task specs and their physical success predicates.

A task names the free bodies it uses, how to place them (a seeded sampler),
the instruction a policy is given, a success predicate over simulator ground
truth, a step cap, and the pick-and-place goal an oracle can play.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw


@dataclasses.dataclass(frozen=True)
class PickPlaceGoal:
    """What a scripted expert needs to know about a pick-and-place task."""

    object_body: str            # model-scoped body name, e.g. 'block::block'
    target_body: str
    object_half_height: float   # object frame origin to its bottom (m)
    target_surface: float       # height of the receptacle's support surface above its frame
    target_rim: float           # rim height above the support surface
    grasp_symmetry_deg: float   # yaw symmetry of the object's grasp faces (90 for a cube)


@dataclasses.dataclass(frozen=True)
class WorldState:
    """What a success predicate may look at (all ground truth)."""

    poses: dict[str, RigidTransform]              # model-scoped body name -> pose
    speeds: dict[str, float]                      # body name -> linear speed (m/s)
    tcp: RigidTransform
    gripper_width: float
    gripper_open_width: float


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    name: str
    instruction: str
    bodies: tuple[str, ...]
    sample_placement: Callable[[np.random.Generator], dict[str, RigidTransform]]
    success: Callable[[WorldState], bool]
    goal: PickPlaceGoal | None = None
    max_steps: int = 50


def resting_in(state: WorldState, obj: str, target: str, *, half_height: float,
               surface: float, radius: float, max_gap: float = 0.01,
               max_speed: float = 0.03) -> bool:
    """`obj` rests on `target`'s support surface, inside `radius` of its centre."""
    X_o, X_t = state.poses[obj], state.poses[target]
    d = X_o.translation() - X_t.translation()
    horizontal = float(np.hypot(d[0], d[1]))
    # Lowest point of a box-like object: its centre minus the half height
    # along whichever axis is vertical, which the rotation tells.
    bottom = X_o.translation()[2] - half_height * float(
        np.max(np.abs(X_o.rotation().matrix()[2, :])))
    gap = bottom - (X_t.translation()[2] + surface)
    return (horizontal <= radius and -0.006 <= gap <= max_gap
            and state.speeds.get(obj, 0.0) <= max_speed)


def gripper_released_and_clear(state: WorldState, obj: str, *, top: float,
                               clearance: float = 0.015, open_fraction: float = 0.85) -> bool:
    """Fingers open and the tool centre above the object's top, or away from it."""
    if state.gripper_width < open_fraction * state.gripper_open_width:
        return False
    p_tcp, p_obj = state.tcp.translation(), state.poses[obj].translation()
    above = p_tcp[2] - (p_obj[2] + top) >= clearance
    away = float(np.hypot(*(p_tcp[:2] - p_obj[:2]))) >= 0.08
    return above or away


# -- block_to_plate --------------------------------------------------------------------
BLOCK = "block::block"
PLATE = "plate::plate"
BLOCK_HALF = 0.02
PLATE_SURFACE = 0.012
PLATE_RADIUS = 0.09


def _block_to_plate_placement(rng: np.random.Generator) -> dict[str, RigidTransform]:
    """Block and plate anywhere in the reachable table region, at least 15 cm apart."""
    region_lo, region_hi = np.array([0.40, -0.22]), np.array([0.65, 0.22])
    while True:
        block_xy = rng.uniform(region_lo, region_hi)
        plate_xy = rng.uniform(region_lo, region_hi)
        if np.linalg.norm(block_xy - plate_xy) >= 0.17:
            break
    yaw = rng.uniform(-np.pi / 4, np.pi / 4)
    return {
        BLOCK: RigidTransform(RollPitchYaw(0, 0, yaw), [*block_xy, BLOCK_HALF + 1e-4]),
        PLATE: RigidTransform([*plate_xy, 1e-4]),
    }


def _block_to_plate_success(state: WorldState) -> bool:
    return (resting_in(state, BLOCK, PLATE, half_height=BLOCK_HALF, surface=PLATE_SURFACE,
                       radius=PLATE_RADIUS - 0.015)
            and gripper_released_and_clear(state, BLOCK, top=BLOCK_HALF))


BLOCK_TO_PLATE = TaskSpec(
    name="block_to_plate",
    instruction="Pick up the red block and put it on the plate.",
    bodies=(BLOCK, PLATE),
    sample_placement=_block_to_plate_placement,
    success=_block_to_plate_success,
    goal=PickPlaceGoal(object_body=BLOCK, target_body=PLATE, object_half_height=BLOCK_HALF,
                       target_surface=PLATE_SURFACE, target_rim=0.01, grasp_symmetry_deg=90.0),
)

TASKS: dict[str, TaskSpec] = {t.name: t for t in (BLOCK_TO_PLATE,)}


class UnknownTaskError(KeyError):
    def __str__(self):
        return self.args[0]


def get_task(name: str) -> TaskSpec:
    try:
        return TASKS[name]
    except KeyError:
        raise UnknownTaskError(
            f"unknown task {name!r}; known tasks: {', '.join(sorted(TASKS))}") from None
