"""Declarative task specs and their physical success predicates.

A task names the models it needs, how to place them (a seeded sampler), the
instruction a policy is given, a success predicate over simulator ground
truth, a step cap, and the pick-and-place goal an oracle can play.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.tasks.catalogue import OBJECTS, RECEPTACLES, ObjectInfo, ReceptacleInfo


@dataclasses.dataclass(frozen=True)
class PickPlaceGoal:
    """What a scripted expert needs to know about a pick-and-place task."""

    object_body: str            # model-scoped body name, e.g. 'block::block'
    target_body: str
    grasp_point: tuple[float, float, float]  # where the finger pads close, object frame (m)
    object_centre: tuple[float, float, float]  # object frame (m)
    object_half_height: float   # centre to bottom (and top) resting upright (m)
    target_surface: float       # height of the receptacle's support surface above its frame
    target_rim: float           # rim height above the support surface
    grasp_axis: str = "x"       # object axis the fingers close along
    grasp_symmetry_deg: float = 90.0  # yaw symmetry of that grasp (0: round, any yaw)


@dataclasses.dataclass(frozen=True)
class WorldState:
    """What a success predicate may look at (all ground truth)."""

    poses: dict[str, RigidTransform]              # model-scoped body name -> pose
    speeds: dict[str, float]                      # body name -> linear speed (m/s)
    tcp: RigidTransform
    gripper_width: float
    gripper_open_width: float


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
    max_steps: int = 50
    held_out: bool = False            # never shown in fine-tuning demonstrations
    # Embodiment fields the task sets, e.g. a 1 cm step for fine-grained work.
    embodiment_overrides: dict = dataclasses.field(default_factory=dict)


# -- predicates -------------------------------------------------------------------------
def resting_in(state: WorldState, obj: ObjectInfo, receptacle: ReceptacleInfo,
               max_speed: float = 0.03) -> bool:
    """`obj` lies on `receptacle`'s support surface, inside its usable radius,
    and has come to rest (not held above it, not on the rim, not outside)."""
    centre = state.poses[obj.body] @ np.asarray(obj.centre, dtype=float)
    d = centre - state.poses[receptacle.body].translation()
    horizontal = float(np.hypot(d[0], d[1]))
    height = d[2] - receptacle.surface      # centre above the support surface
    # Upright the centre is half_height up; tipped over it may sit higher or lower.
    h = obj.half_height
    lying = 0.4 * h - 0.006 <= height <= 2.0 * h + 0.01
    return horizontal <= receptacle.radius and lying and state.speeds[obj.body] <= max_speed


def gripper_released_and_clear(state: WorldState, obj: ObjectInfo, *, clearance: float = 0.015,
                               open_fraction: float = 0.85) -> bool:
    """Fingers open and the tool centre above the object's top, or away from it."""
    if state.gripper_width < open_fraction * state.gripper_open_width:
        return False
    p_tcp = state.tcp.translation()
    p_obj = state.poses[obj.body] @ np.asarray(obj.centre, dtype=float)
    above = p_tcp[2] - (p_obj[2] + obj.half_height) >= clearance
    away = float(np.hypot(*(p_tcp[:2] - p_obj[:2]))) >= 0.08
    return above or away


# -- object-to-receptacle tasks -----------------------------------------------------------
PLACEMENT_REGION = PlacementRegion(np.array([0.40, -0.22]), np.array([0.65, 0.22]))


def pick_place_task(obj_name: str, receptacle_name: str, held_out: bool = False, *,
                    name: str | None = None, instruction: str | None = None,
                    yaw_deg: float | None = None, embodiment_overrides: dict | None = None,
                    max_steps: int = 50) -> TaskSpec:
    """Put `obj_name` on or in `receptacle_name`. `yaw_deg` fixes the object's
    yaw (else it is drawn in +-45 deg); `embodiment_overrides` e.g. sets the
    step sizes the task is played with."""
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
        z = obj.half_height - obj.centre[2] + 1e-4   # resting on the table
        return {obj.body: RigidTransform(RollPitchYaw(0, 0, yaw), [*a, z]),
                rec.body: RigidTransform([*b, rec.rest_height + 1e-4])}

    def success(state: WorldState) -> bool:
        return resting_in(state, obj, rec) and gripper_released_and_clear(state, obj)

    return TaskSpec(
        name=name or f"{obj.name}_to_{rec.name}",
        instruction=instruction or (f"Pick up {obj.description} and put it "
                                    f"{'in' if rec.rim > 0.02 else 'on'} {rec.description}."),
        models={obj.name: obj.file, rec.name: rec.file},
        bodies=(obj.body, rec.body), sample_placement=placement, success=success,
        goal=PickPlaceGoal(object_body=obj.body, target_body=rec.body,
                           grasp_point=obj.grasp_point, object_centre=obj.centre,
                           object_half_height=obj.half_height, target_surface=rec.surface,
                           target_rim=rec.rim,
                           grasp_axis=obj.grasp_axis, grasp_symmetry_deg=obj.grasp_symmetry_deg),
        held_out=held_out, embodiment_overrides=dict(embodiment_overrides or {}),
        max_steps=max_steps)


# The paper's cross-task set: five objects x {plate, bowl}; the teddy bear and
# the chess piece are held out of fine-tuning demonstrations.
CROSS_TASK_OBJECTS = ("block", "banana", "tennis_ball", "teddy_bear", "chess_piece")
HELD_OUT_OBJECTS = ("teddy_bear", "chess_piece")


# Sec. 5.3 capability scenarios built from the same factory.
FINE_STEP = {"fine_step": 0.01, "coarse_step": 0.02}
CAPABILITY_TASKS = ("block_stacking", "carrot_grasp_0", "carrot_grasp_45", "carrot_grasp_90")


def _registry() -> dict[str, TaskSpec]:
    tasks = {}
    for obj in CROSS_TASK_OBJECTS:
        for rec in ("plate", "bowl"):
            task = pick_place_task(obj, rec, held_out=obj in HELD_OUT_OBJECTS)
            tasks[task.name] = task
    tasks["block_stacking"] = pick_place_task(
        "block", "blue_block", name="block_stacking",
        instruction="Stack the red block on top of the blue block.",
        # With 1-2 cm steps the shortest sequence alone is 40-50 units.
        embodiment_overrides=FINE_STEP, max_steps=80)
    # The carrot lies at 0, 45 or 90 degrees to the open fingers: the last two
    # need ROTATE units before the grasp.
    for angle in (0, 45, 90):
        tasks[f"carrot_grasp_{angle}"] = pick_place_task(
            "carrot", "plate", name=f"carrot_grasp_{angle}", yaw_deg=float(angle),
            instruction="Pick up the carrot and put it on the plate.")
    return tasks


TASKS: dict[str, TaskSpec] = _registry()


class UnknownTaskError(KeyError):
    def __str__(self):
        return self.args[0]


def get_task(name: str) -> TaskSpec:
    try:
        return TASKS[name]
    except KeyError:
        raise UnknownTaskError(
            f"unknown task {name!r}; known tasks: {', '.join(sorted(TASKS))}") from None
