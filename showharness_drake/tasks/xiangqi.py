"""The chess-cannon placement (Sec. 5.4): on a xiangqi board, play the
opening "cannon two to five", the red cannon on file two moved along its
rank to the centre file. Knowing which piece and which point is the
planning; setting a small disc down on the point is the grounding. The
target_bbox condition (tasks/cues.py) hands the VLM the target's box.

The board (models/objects/xiangqi_board.sdf) is red's half: files 1..9
numbered from red's right (-y in the board's frame), ranks 1..5 from red's
side (-x), points XIANGQI_SPACING apart; its frame is the point of file 5,
rank 3. Red sits on the robot's side.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.tasks.catalogue import OBJECTS, RECEPTACLES
from showharness_drake.tasks.layout import fixed_layout_check, goal_for, resting_pose
from showharness_drake.tasks.predicates import gripper_released_and_clear
from showharness_drake.tasks.task_types import TaskSpec, WorldState

XIANGQI_SPACING = 0.035
BOARD = RECEPTACLES["xiangqi_board"]
CANNON = OBJECTS["xiangqi_cannon"]
MOVED = CANNON.instance("cannon_two", "the red cannon on file two")
OTHER = CANNON.instance("cannon_eight", "the red cannon on file eight")
START, TARGET, OTHER_POINT = (3, 2), (3, 5), (3, 8)      # (rank, file)
CUE_HALF_SIDE = 0.016   # the cue boxes a piece-sized square over the target point


def point_xy(rank: int, file: int) -> np.ndarray:
    """A point's (x, y) in the board's frame."""
    return np.array([(rank - 3) * XIANGQI_SPACING, (file - 5) * XIANGQI_SPACING])


def nearest_point(state: WorldState, piece) -> tuple[int, int]:
    """(rank, file) of the board point nearest the piece's centre: where a
    player reads it as standing (possibly off the printed grid)."""
    X_board = state.poses[BOARD.body]
    centre = X_board.inverse() @ (state.poses[piece.body] @ np.asarray(piece.centre, dtype=float))
    return (3 + int(np.round(centre[0] / XIANGQI_SPACING)),
            5 + int(np.round(centre[1] / XIANGQI_SPACING)))


def cannon_on_centre_file(state: WorldState) -> bool:
    """The moved cannon stands upright, at rest, on the table within half a
    spacing of the target point; the other cannon is still on its own point;
    the hand has let go and is clear."""
    X = state.poses[MOVED.body]
    upright = X.rotation().matrix()[2, 2] >= np.cos(np.radians(20))
    down = abs(X.translation()[2]) < 0.005          # standing on the table, not on a piece
    resting = state.speeds[MOVED.body] <= 0.03
    return bool(upright and down and resting and nearest_point(state, MOVED) == TARGET
                and nearest_point(state, OTHER) == OTHER_POINT
                and gripper_released_and_clear(state, MOVED))


def chess_cannon_task() -> TaskSpec:
    check_region = fixed_layout_check("chess_cannon")

    def placement(rng, region=None):
        check_region(region)
        X_board = RigidTransform(RollPitchYaw(0, 0, rng.uniform(-np.pi / 18, np.pi / 18)),
                                 [rng.uniform(0.50, 0.54), rng.uniform(-0.04, 0.04), 1e-4])
        poses = {BOARD.body: X_board}
        for piece, point in ((MOVED, START), (OTHER, OTHER_POINT)):
            xy = X_board @ np.array([*(point_xy(*point) + rng.uniform(-0.003, 0.003, 2)), 0.0])
            poses[piece.body] = resting_pose(piece, xy[:2], rng.uniform(-np.pi, np.pi))
        return poses

    def cue_box(poses):
        X_board = poses[BOARD.body]
        x, y = point_xy(*TARGET)
        h = CUE_HALF_SIDE
        return np.array([X_board @ np.array([x + dx, y + dy, z])
                         for dx in (-h, h) for dy in (-h, h) for z in (0.0, 2 * CANNON.half_height)])

    return TaskSpec(
        name="chess_cannon",
        instruction="On the xiangqi board, play the opening move 'cannon two to five': move the "
                    "red cannon on file two (files count from red's right; red plays from the "
                    "robot's side) along its rank to the centre file.",
        models={MOVED.name: MOVED.file, OTHER.name: OTHER.file, BOARD.name: BOARD.file},
        bodies=(MOVED.body, BOARD.body, OTHER.body), sample_placement=placement,
        success=cannon_on_centre_file,
        # Set down, not dropped: a disc let go from a centimetre skids off the point.
        goal=goal_for(MOVED, BOARD, spot=point_xy(*TARGET), align_held_object=True,
                      obstacles=[OTHER], place_clearance=0.004),
        fixed_layout=True, cue_box=cue_box)


def xiangqi_tasks() -> dict[str, TaskSpec]:
    task = chess_cannon_task()
    return {task.name: task}
