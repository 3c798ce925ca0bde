"""A two-arm task with an articulated object, for the AgileX pair (the
paper's qualitative bimanual demo, Sec. 5.4: "coordinating two arms to open a
drawer and place an object inside"), on diagrams/agilex_dual_sim.yaml.

open_drawer_place: a cabinet stands welded to the table between the arms
(models/objects/drawer.sdf: its front at x = 0.54, centred on y = 0.03), its
drawer shut. The left arm grasps the drawer's handle, pulls the drawer out
10 cm and holds it; the right arm then picks up the red block on its side of
the table and puts it in the open drawer; once the right arm is done, the left
lets go. Success: the block rests inside the drawer's box, the drawer is open
at least OPEN_ENOUGH, and both hands are open and clear of the block.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from showharness_drake.tasks.catalogue import OBJECTS, ReceptacleInfo
from showharness_drake.tasks.dual import hands_released_and_clear
from showharness_drake.tasks.layout import fixed_layout_check, fixed_sequence, goal_for, resting_pose
from showharness_drake.tasks.predicates import resting_in
from showharness_drake.tasks.task_types import PickPlaceGoal, PullAndHoldGoal, TaskSpec, WorldState

MODEL = "package://showharness_models/objects/drawer.sdf"
DRAWER_BODY, CABINET_BODY = "drawer::drawer", "drawer::cabinet"
# The drawer as a receptacle: its inner floor (frame at its centre, the floor
# surface 1 cm up), 5 cm walls. Only the part pulled out of the cabinet can
# be reached; "inside" is the whole inner box.
DRAWER = ReceptacleInfo("drawer", "the drawer", surface=0.01, rim=0.05, radius=0.0,
                        footprint=0.12, half_extent=(0.08, 0.09))
SHUT_OFFSET = 0.09          # drawer frame ahead of the cabinet frame (x) when shut (m)
FRONT_TOP = 0.075           # the front panel's top, drawer frame (m)
CABINET_TOP = 0.10          # cabinet frame (m)
HANDLE = (-0.11, 0.07, 0.05)    # handle centre, drawer frame
HANDLE_HALF_HEIGHT = 0.01
PULL = 0.10                 # how far the holding arm pulls it out (m)
OPEN_ENOUGH = 0.08          # success wants it open at least this far (m)
# Where the block goes, drawer frame: 3 cm behind the front panel's inside,
# at world y = 0 once pulled out (the placing arm reaches y <= 0.06).
SPOT = (-0.03, -0.03)


def drawer_opening(state: WorldState) -> float:
    """How far the drawer is pulled out of the cabinet (m)."""
    d = state.poses[CABINET_BODY].inverse() @ state.poses[DRAWER_BODY].translation()
    return SHUT_OFFSET - float(d[0])


def open_drawer_place_task() -> TaskSpec:
    block = OBJECTS["block"]
    check_region = fixed_layout_check("open_drawer_place")

    def placement(rng, region=None):
        check_region(region)
        # On the right arm's side, clear of the cabinet (y >= -0.085). Turned
        # at most 20 degrees, so the placing hand's fingers close within 15
        # degrees of y: opened across the drawer diagonally, they reached its
        # front panel on letting go (seed 0 at 42 degrees).
        return {block.body: resting_pose(block, [rng.uniform(0.44, 0.58), rng.uniform(-0.36, -0.20)],
                                         rng.uniform(-np.pi / 9, np.pi / 9))}

    def success(state):
        return (resting_in(state, block, DRAWER) and drawer_opening(state) >= OPEN_ENOUGH
                and hands_released_and_clear(state, [block]))

    handle = PickPlaceGoal(
        object_body=DRAWER_BODY, target_body=None, grasp_point=HANDLE, object_centre=HANDLE,
        object_half_height=HANDLE_HALF_HEIGHT, target_surface=0.0, target_rim=0.0,
        grasp_axis="y", grasp_symmetry_deg=180.0,
        obstacles=((DRAWER_BODY, FRONT_TOP), (CABINET_BODY, CABINET_TOP)))
    place = dataclasses.replace(
        goal_for(block, DRAWER, spot=SPOT),
        obstacles=((DRAWER_BODY, FRONT_TOP), (CABINET_BODY, CABINET_TOP)))
    return TaskSpec(
        name="open_drawer_place",
        instruction="Open the drawer and put the red block inside: the left arm pulls the "
                    "drawer open by its handle and holds it, the right arm puts the red block "
                    "in the drawer.",
        models={block.name: block.file, "drawer": MODEL},
        bodies=(block.body, DRAWER_BODY, CABINET_BODY), sample_placement=placement,
        success=success, max_steps=150, fixed_layout=True,
        arm_plans={"left": PullAndHoldGoal(handle, (-PULL, 0.0), hold_for="right",
                                           release_top=FRONT_TOP),
                   "right": fixed_sequence((place,))},
        arm_waits_for={"right": "left"})


def articulated_tasks() -> dict[str, TaskSpec]:
    return {t.name: t for t in (open_drawer_place_task(),)}
