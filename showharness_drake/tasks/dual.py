"""Two-arm tasks for the AgileX pair (Sec. 5.3 "multi-arm coordination"):
the rig of diagrams/agilex_dual_sim.yaml, arms `left` (+y) and `right` (-y),
based at (0.30, +-0.22) on the table's near edge.

- tidy_the_table: each arm clears the two objects on its side into its own
  bowl, side by side; the arms work at the same time.
- pass_the_banana: the banana starts on the right, out of the left arm's
  reach; the plate is on the left, out of the right arm's reach. The right
  arm sets the banana down in the middle of the table, where both reach, and
  goes back to its start; then the left arm takes it to the plate. The
  handover is made through the table, not from hand to hand in the air.

Each task gives every arm its own plan and says which arm waits for which;
the joint oracle (agent/policies/joint_oracle.py) plays them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.math import RigidTransform

from showharness_drake.tasks.catalogue import OBJECTS, RECEPTACLES
from showharness_drake.tasks.layout import (
    fixed_layout_check, fixed_sequence, goal_for, resting_pose)
from showharness_drake.tasks.predicates import resting_in
from showharness_drake.tasks.task_types import MAX_PLACEMENT_TRIES, TaskSpec, WorldState

ARMS = ("left", "right")
SIDE = {"left": 1.0, "right": -1.0}          # the sign of y on each arm's side
HANDOVER_SPOT = (0.50, 0.0)                   # the middle, reached by both arms
HAND_CLEARANCE = 0.015                        # tool centre above a released object's top


def hands_released_and_clear(state: WorldState, objects, *, open_fraction: float = 0.85) -> bool:
    """Every hand open and, over each object, at least HAND_CLEARANCE above its
    top or 8 cm away from it sideways."""
    for hand in state.hands.values():
        if hand.gripper_width < open_fraction * hand.gripper_open_width:
            return False
        p_tcp = hand.tcp.translation()
        for obj in objects:
            p_obj = state.poses[obj.body] @ np.asarray(obj.centre, dtype=float)
            above = p_tcp[2] - (p_obj[2] + obj.half_height) >= HAND_CLEARANCE
            away = float(np.hypot(*(p_tcp[:2] - p_obj[:2]))) >= 0.08
            if not (above or away):
                return False
    return True


def _spread(rng, lo, hi, footprints, fixed=()) -> list[np.ndarray]:
    """Points in the rectangle lo..hi whose footprints do not overlap each other
    or the already placed (point, footprint) pairs, 3 cm apart at least."""
    for _ in range(MAX_PLACEMENT_TRIES):
        points = [rng.uniform(lo, hi) for _ in footprints]
        placed = list(fixed) + list(zip(points, footprints))
        if all(np.linalg.norm(a - b) >= fa + fb + 0.03
               for i, (a, fa) in enumerate(placed) for b, fb in placed[i + 1:]):
            return points
    raise ValueError(f"cannot spread {len(footprints)} objects in {lo}..{hi}")


# -- tidy the table -------------------------------------------------------------------------
TIDY_OBJECTS = {"left": ("block", "chess_piece"), "right": ("tennis_ball", "letter_h")}
# Where the two objects go in the bowl (bowl frame, m): side by side, not on
# top of each other. The first goes near its spot; the second as far from
# the first as the bowl's wall lets it and the opened fingers (oracle_place.py):
# a 2 cm lattice misses a spot by up to a centimetre a side, and a 6.5 cm
# ball and a 5 cm cube leave an 18 cm bowl little room for that.
BOWL_SPOTS = ((0.045, 0.0), (-0.045, 0.0))
BOWL_INNER_RADIUS = 0.09                      # centre to wall (models/objects/rig_bowl.sdf)
# The rig's bowl (models/objects/rig_bowl.sdf): the catalogue's bowl with an
# octagonal wall and point-contact feet, cheaper to draw and to step on the
# two-arm rig; the same inside, rim and footprint.
RIG_BOWL = dataclasses.replace(RECEPTACLES["bowl"], model="rig_bowl")


def tidy_the_table_task(bowl=RIG_BOWL) -> TaskSpec:
    """`bowl`: the receptacle each arm's bowl is an instance of (bench/
    bench_rig_profile.py compares the catalogue's)."""
    bowls = {arm: bowl.instance(f"bowl_{arm}", f"the {arm} bowl") for arm in ARMS}
    objects = {arm: tuple(OBJECTS[n] for n in names) for arm, names in TIDY_OBJECTS.items()}
    check_region = fixed_layout_check("tidy_the_table")

    def placement(rng, region=None):
        check_region(region)
        poses = {}
        for arm in ARMS:
            s = SIDE[arm]
            centre = np.array([rng.uniform(0.46, 0.54), s * rng.uniform(0.40, 0.43)])
            poses[bowls[arm].body] = RigidTransform([*centre, bowls[arm].rest_height + 1e-4])
            lo, hi = np.array([0.42, 0.06]), np.array([0.60, 0.26])
            if s < 0:
                lo, hi = np.array([lo[0], -hi[1]]), np.array([hi[0], -lo[1]])
            points = _spread(rng, lo, hi, [o.footprint for o in objects[arm]],
                             fixed=[(centre, bowls[arm].footprint)])
            for obj, p in zip(objects[arm], points):
                poses[obj.body] = resting_pose(obj, p, rng.uniform(-np.pi / 4, np.pi / 4))
        return poses

    def plan_for(arm):
        mine = objects[arm]
        return fixed_sequence(tuple(
            goal_for(o, bowls[arm], spot=spot, obstacles=[x for x in mine if x is not o] + [bowls[arm]],
                     room=BOWL_INNER_RADIUS, clear_of=mine[:k])
            for k, (o, spot) in enumerate(zip(mine, BOWL_SPOTS))))

    every = [o for arm in ARMS for o in objects[arm]]

    def success(state):
        return (all(resting_in(state, o, bowls[arm]) for arm in ARMS for o in objects[arm])
                and hands_released_and_clear(state, every))

    return TaskSpec(
        name="tidy_the_table",
        instruction="Tidy the table: each arm puts the two objects on its side into the bowl "
                    "on its side (left: the red block and the chess piece; right: the tennis "
                    "ball and the letter block H).",
        models={**{o.name: o.file for o in every}, **{b.name: b.file for b in bowls.values()}},
        bodies=(*(o.body for o in every), *(b.body for b in bowls.values())),
        sample_placement=placement, success=success, max_steps=120, fixed_layout=True,
        arm_plans={arm: plan_for(arm) for arm in ARMS})


# -- pass the banana ------------------------------------------------------------------------

def pass_the_banana_task() -> TaskSpec:
    banana, plate = OBJECTS["banana"], RECEPTACLES["plate"]
    check_region = fixed_layout_check("pass_the_banana")

    def placement(rng, region=None):
        check_region(region)
        # The banana lies across the fingers' closing direction at home, give
        # or take 30 degrees: the giving arm sweeps its base joint ~85 degrees
        # to the middle, and its wrist (j6, +-120) must keep the grasp's yaw
        # through that sweep; a grasp turned further than this ran j6 into
        # its limit on the way in 11 of 20 trials.
        return {banana.body: resting_pose(banana, [rng.uniform(0.44, 0.56), rng.uniform(-0.40, -0.34)],
                                          np.pi / 2 + rng.uniform(-np.pi / 6, np.pi / 6)),
                plate.body: RigidTransform([rng.uniform(0.44, 0.54), rng.uniform(0.36, 0.40),
                                            plate.rest_height + 1e-4])}

    def success(state):
        return resting_in(state, banana, plate) and hands_released_and_clear(state, [banana])

    give = goal_for(banana, None, spot=HANDOVER_SPOT)
    take = goal_for(banana, plate)
    return TaskSpec(
        name="pass_the_banana",
        instruction="Pass the banana: the right arm hands the banana over to the left arm "
                    "in the middle of the table, and the left arm puts it on the plate.",
        models={banana.name: banana.file, plate.name: plate.file},
        bodies=(banana.body, plate.body), sample_placement=placement, success=success,
        max_steps=120, fixed_layout=True,
        arm_plans={"right": fixed_sequence((give,)), "left": fixed_sequence((take,))},
        arm_waits_for={"left": "right"})


def dual_arm_tasks() -> dict[str, TaskSpec]:
    return {t.name: t for t in (tidy_the_table_task(), pass_the_banana_task())}
