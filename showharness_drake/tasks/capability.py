"""The Sec. 5.3 capability scenarios on one arm: fine-grained stacking and
peg insertion (1-2 cm steps), the carrot at three angles (ROTATE units), a
block hidden under one of three cups, letter blocks that spell SHOW, and
three objects put away in a demonstrated order."""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform

from showharness_drake.tasks.catalogue import OBJECTS, RECEPTACLES, ObjectInfo, ReceptacleInfo
from showharness_drake.tasks.layout import (
    fixed_layout_check, fixed_sequence, goal_for, resting_pose)
from showharness_drake.tasks.pick_place import pick_place_task
from showharness_drake.tasks.predicates import gripper_released_and_clear, resting_in
from showharness_drake.tasks.task_types import MAX_PLACEMENT_TRIES, TaskSpec, WorldState


FINE_STEP = {"fine_step": 0.01, "coarse_step": 0.02}
PEG_INSERT_DEPTH = 0.02     # peg bottom at least this far below the base's top face
# Seated on the hole's floor, the peg can lean on the rim by up to ~28 deg in
# the 8 mm of play; lying across the base it cannot be deep in the hole.
PEG_MAX_TILT_DEG = 30.0


def peg_inserted(state: WorldState, peg: ObjectInfo, base: ReceptacleInfo) -> bool:
    """The peg stands in the hole (its bottom within the play per axis,
    `base.radius`), at least PEG_INSERT_DEPTH deep, leaning no more than the
    hole allows, at rest; gripper clear."""
    X_peg, X_base = state.poses[peg.body], state.poses[base.body]
    bottom = X_base.inverse() @ X_peg.translation()   # the peg's frame is its bottom centre
    upright = X_peg.rotation().matrix()[2, 2] >= np.cos(np.radians(PEG_MAX_TILT_DEG))
    inside = max(abs(bottom[0]), abs(bottom[1])) <= base.radius + 0.002
    deep = base.top - bottom[2] >= PEG_INSERT_DEPTH
    return (upright and inside and deep and state.speeds[peg.body] <= 0.03
            and gripper_released_and_clear(state, peg))


def _scatter(rng, n: int, lo, hi, gap: float) -> list[np.ndarray]:
    """`n` points in the rectangle lo..hi, pairwise at least `gap` apart."""
    for _ in range(MAX_PLACEMENT_TRIES):
        points = [rng.uniform(lo, hi) for _ in range(n)]
        if all(np.linalg.norm(a - b) >= gap for i, a in enumerate(points) for b in points[i + 1:]):
            return points
    raise ValueError(f"cannot scatter {n} objects {gap} m apart in {lo}..{hi}")


# Hidden block: a 3 cm block under one of three upside-down cups in a row.
CUP_SPACING = 0.10
CUP_SET_ASIDE = 0.13        # a lifted cup is put down this far toward the robot
CUPS = tuple(OBJECTS["cup"].instance(f"cup_{side}", f"the {side} cup")
             for side in ("left", "middle", "right"))


def hidden_block_task() -> TaskSpec:
    block, plate = OBJECTS["small_block"], RECEPTACLES["plate"]
    check_region = fixed_layout_check("hidden_block")

    def placement(rng, region=None):
        check_region(region)
        x0, y0 = rng.uniform(0.56, 0.60), rng.uniform(-0.03, 0.03)
        poses = {}
        # Image left is -y: the left cup has the smallest y.
        for i, cup in enumerate(CUPS):
            xy = [x0 + rng.uniform(-0.01, 0.01), y0 + (i - 1) * CUP_SPACING + rng.uniform(-0.01, 0.01)]
            poses[cup.body] = resting_pose(cup, xy, rng.uniform(-np.pi / 8, np.pi / 8))
        under = poses[CUPS[int(rng.integers(3))].body].translation()
        poses[block.body] = resting_pose(block, under, rng.uniform(-np.pi / 4, np.pi / 4))
        poses[plate.body] = RigidTransform([rng.uniform(0.42, 0.48), rng.choice([-1, 1]) * 0.28, 1e-4])
        return poses

    def plan(poses, done):
        block_xy = poses[block.body].translation()[:2]
        covered = any(np.linalg.norm(poses[c.body].translation()[:2] - block_xy) < 0.02 for c in CUPS)
        if covered:
            # Search as a person would: lift the cups left to right until the block shows.
            moved = {g.object_body for g in done}
            left = [c for c in CUPS if c.body not in moved]
            if not left:
                return None
            cup = min(left, key=lambda c: poses[c.body].translation()[1])
            p = poses[cup.body].translation()
            others = [c for c in CUPS if c is not cup] + [block, plate]
            return goal_for(cup, None, spot=(p[0] - CUP_SET_ASIDE, p[1]), obstacles=others)
        if any(g.object_body == block.body for g in done):
            return None
        return goal_for(block, plate, obstacles=CUPS)

    def success(state):
        return resting_in(state, block, plate) and gripper_released_and_clear(state, block)

    return TaskSpec(
        name="hidden_block",
        instruction="A red block is hidden under one of the three cups. Find it and put it on the plate.",
        models={**{c.name: c.file for c in CUPS}, block.name: block.file, plate.name: plate.file},
        bodies=(block.body, plate.body, *(c.body for c in CUPS)),
        sample_placement=placement, success=success, plan=plan, max_steps=150, fixed_layout=True)


# Letter blocks: spell SHOW left to right (in the agent view: along +y) in a row.
WORD = "show"
LETTERS = tuple(OBJECTS[f"letter_{c}"] for c in WORD)
LETTER_SLOTS = tuple((0.44, y) for y in (-0.15, -0.05, 0.05, 0.15))   # where the oracle lays the word
LETTER_MIN_GAP = 0.055      # neighbours' centres at least this far apart along the row
LETTER_ROW_SPREAD = 0.04    # centres within this band across the row


def spells_show(state: WorldState) -> bool:
    """All four blocks rest upright on the table, in one row, reading S-H-O-W
    left to right, each letter upright within 45 degrees; gripper clear."""
    poses = [state.poses[o.body] for o in LETTERS]
    p = np.array([X.translation() for X in poses])
    resting = all(abs(z) < 0.005 for z in p[:, 2]) and all(
        state.speeds[o.body] <= 0.03 for o in LETTERS)
    upright = all(X.rotation().matrix()[2, 2] >= np.cos(np.radians(20)) for X in poses)
    # A letter's up is its block's -x: it reads upright when that points to world -x.
    readable = all(X.rotation().matrix()[0, 0] >= np.cos(np.radians(45)) for X in poses)
    in_order = all(b - a >= LETTER_MIN_GAP for a, b in zip(p[:-1, 1], p[1:, 1]))
    in_row = np.ptp(p[:, 0]) <= LETTER_ROW_SPREAD
    clear = all(gripper_released_and_clear(state, o) for o in LETTERS)
    return bool(resting and upright and readable and in_order and in_row and clear)


def spell_show_task() -> TaskSpec:
    check_region = fixed_layout_check("spell_show")

    def placement(rng, region=None):
        check_region(region)
        while True:
            points = _scatter(rng, 4, np.array([0.54, -0.24]), np.array([0.66, 0.24]), 0.085)
            if [int(i) for i in np.argsort([q[1] for q in points])] != [0, 1, 2, 3]:
                break   # not already spelled
        return {o.body: resting_pose(o, q, rng.uniform(-np.pi / 9, np.pi / 9))
                for o, q in zip(LETTERS, points)}

    goals = tuple(goal_for(o, None, spot=slot, obstacles=[x for x in LETTERS if x is not o])
                  for o, slot in zip(LETTERS, LETTER_SLOTS))
    return TaskSpec(
        name="spell_show",
        instruction="Arrange the letter blocks in a row so that they spell SHOW from left to right.",
        models={o.name: o.file for o in LETTERS}, bodies=tuple(o.body for o in LETTERS),
        sample_placement=placement, success=spells_show, plan=fixed_sequence(goals),
        max_steps=160, fixed_layout=True)


# Put away three objects in a tray in a fixed order that only a demonstration shows.
PUT_AWAY_ORDER = ("tennis_ball", "block", "chess_piece")
TRAY_SPOTS = ((-0.09, 0.0), (0.0, 0.0), (0.09, 0.0))   # along the tray, first to last


def put_away_task() -> TaskSpec:
    objs = tuple(OBJECTS[n] for n in PUT_AWAY_ORDER)
    tray = RECEPTACLES["tray"]
    check_region = fixed_layout_check("put_away_in_order")

    def placement(rng, region=None):
        check_region(region)
        # The tray along x on one side, the objects scattered on the other.
        side = rng.choice([-1.0, 1.0])
        poses = {tray.body: RigidTransform([rng.uniform(0.50, 0.54), side * rng.uniform(0.13, 0.16),
                                            1e-4])}
        lo, hi = (np.array([0.42, 0.02]), np.array([0.64, 0.22]))
        if side > 0:
            lo, hi = np.array([lo[0], -hi[1]]), np.array([hi[0], -lo[1]])
        points = _scatter(rng, 3, lo, hi, 0.10)
        rng.shuffle(points)
        for o, q in zip(objs, points):
            poses[o.body] = resting_pose(o, q, rng.uniform(-np.pi / 4, np.pi / 4))
        return poses

    def put_away(state):
        return {o.body for o in objs if resting_in(state, o, tray)}

    def success(state):
        return (state.arrivals == tuple(o.body for o in objs)
                and all(resting_in(state, o, tray) and gripper_released_and_clear(state, o)
                        for o in objs))

    goals = tuple(goal_for(o, tray, spot=spot, obstacles=[x for x in objs if x is not o])
                  for o, spot in zip(objs, TRAY_SPOTS))
    return TaskSpec(
        name="put_away_in_order",
        # "Tidy up" is all the paper gives without a demonstration; the order
        # has to come from one (--demo-video, or a task outline).
        instruction="Tidy up: put the three objects in the tray, one at a time, "
                    "in the order the demonstration shows.",
        models={**{o.name: o.file for o in objs}, tray.name: tray.file},
        bodies=(*(o.body for o in objs), tray.body), sample_placement=placement,
        success=success, plan=fixed_sequence(goals), arrivals=put_away, max_steps=130,
        fixed_layout=True)


CAPABILITY_TASKS = ("block_stacking", "peg_insertion", "carrot_grasp_0", "carrot_grasp_45",
                    "carrot_grasp_90", "hidden_block", "spell_show", "put_away_in_order")


def capability_tasks() -> dict[str, TaskSpec]:
    """The tasks of CAPABILITY_TASKS, in that order."""
    tasks = {}
    tasks["block_stacking"] = pick_place_task(
        "block", "blue_block", name="block_stacking",
        instruction="Stack the red block on top of the blue block.",
        # With 1-2 cm steps the shortest sequence alone is 40-50 units.
        embodiment_overrides=FINE_STEP, max_steps=80)
    peg, base = OBJECTS["peg"], RECEPTACLES["peg_base"]
    tasks["peg_insertion"] = pick_place_task(
        "peg", "peg_base", name="peg_insertion",
        instruction="Pick up the peg and insert it into the hole in the wooden base.",
        # Let go of the peg only just above the hole's floor: dropped from
        # a centimetre near a wall, it lands leaning in the 8 mm of play.
        embodiment_overrides=FINE_STEP, max_steps=80, align_held_object=True,
        place_clearance=0.004, success=lambda state: peg_inserted(state, peg, base))
    # The carrot lies at 0, 45 or 90 degrees to the open fingers: the last two
    # need ROTATE units before the grasp.
    for angle in (0, 45, 90):
        tasks[f"carrot_grasp_{angle}"] = pick_place_task(
            "carrot", "plate", name=f"carrot_grasp_{angle}", yaw_deg=float(angle),
            instruction="Pick up the carrot and put it on the plate.", needs_rotation=True)
    for task in (hidden_block_task(), spell_show_task(), put_away_task()):
        tasks[task.name] = task
    return tasks
