"""tidy_the_table on the two-Piper rig: the right arm sets a tennis ball and
the letter block H side by side in one bowl. On the Piper's 2 cm lattice
the cell nearest a spot misses it by up to a centimetre a side; the second
object's descent then landed on the first, the arm was pushed off its
setpoint, and the oracle went home with the block still in its fingers
(6 of 20 trials under the paper's protocol). The oracle now lets go over
the cell that leaves the first object most room (agent/policies/oracle_place.py)."""


import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.agent.policies.oracle import OraclePolicy
from showharness_drake.data.episodes import read_episode
from showharness_drake.episode import run_episode
from showharness_drake.policy_registry import make_policy
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task
from showharness_drake.tasks.catalogue import OBJECTS
from showharness_drake.tasks.dual import BOWL_INNER_RADIUS
from showharness_drake.tasks.trial import prepare_trial


@pytest.fixture(scope="module")
def rig():
    return load_scenario("agilex_dual_sim")


def _landing(oracle, goal, poses, held_xy, bowl_xy):
    """Where the held object's centre comes down; asserts the opened fingers
    stay inside the bowl's wall there."""
    place = oracle._targets(goal, poses, 0.03, held_xy)[2]
    tcp = (oracle._R @ (oracle._origin + oracle._f * np.array(place, dtype=float)))[:2]
    across = np.array([-oracle._fingers[1], oracle._fingers[0]])
    for a in (1, -1):
        for b in (1, -1):
            corner = tcp + a * (0.035 + 0.016) * oracle._fingers + b * 0.01 * across
            assert np.linalg.norm(corner - bowl_xy) <= BOWL_INNER_RADIUS
    return tcp + held_xy


def _half_extent(obj, direction, yaw):
    """How far `obj` reaches from its centre along `direction`: a square
    block turned to `yaw` (its faces along the fingers), else its footprint."""
    if not obj.grasp_symmetry_deg:
        return obj.footprint
    faces = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
    return obj.half_height * float(np.sum(np.abs(faces @ direction)))


@pytest.mark.parametrize("arm", ["left", "right"])
def test_the_two_objects_of_a_bowl_land_apart_and_inside_its_wall(rig, arm):
    # Over lattice offsets, holds in the fingers and grasp yaws: the objects
    # and the opened fingers (35 mm out, 16 mm thick, 20 mm wide) always inside
    # the wall, and the two objects apart in all but the few draws where the
    # 2 cm lattice leaves no room (measured 6 %; the nearest cell met in 35 %).
    task = get_task("tidy_the_table")
    spec = next(a.embodiment for a in rig.arms if a.name == arm)
    oracle = OraclePolicy(spec, plan=task.arm_plans[arm])
    rng = np.random.default_rng(25)
    first, second = (OBJECTS[n] for n in {"left": ("block", "chess_piece"),
                                           "right": ("tennis_ball", "letter_h")}[arm])
    draws, met = 300, 0
    for _ in range(draws):
        bowl_xy = np.array([rng.uniform(0.46, 0.54), (1 if arm == "left" else -1) * rng.uniform(0.40, 0.43)])
        bowl = f"bowl_{arm}::rig_bowl"
        poses = {bowl: RigidTransform([*bowl_xy, 0.0]),
                 first.body: RigidTransform([0.5, 0.0, 0.0]), second.body: RigidTransform([0.5, 0.1, 0.0])}
        oracle._origin = spec.R_E.T @ np.array([*rng.uniform(0.0, spec.fine_step, 2), 0.18])
        # The hand starts with its fingers closing along y and turns them at
        # most 45 degrees to a square object's faces.
        yaws = [rng.uniform(-np.pi / 4, np.pi / 4) if o.grasp_symmetry_deg else 0.0 for o in (first, second)]
        oracle._fingers = np.array([-np.sin(yaws[0]), np.cos(yaws[0])])
        g1 = task.arm_plans[arm](poses, ())
        p1 = _landing(oracle, g1, poses, rng.uniform(-0.01, 0.01, 2), bowl_xy)
        poses[first.body] = RigidTransform(RollPitchYaw(0, 0, yaws[0]), [*p1, 0.0])
        oracle._fingers = np.array([-np.sin(yaws[1]), np.cos(yaws[1])])
        g2 = task.arm_plans[arm](poses, (g1,))
        p2 = _landing(oracle, g2, poses, rng.uniform(-0.01, 0.01, 2), bowl_xy)
        for p, obj in ((p1, first), (p2, second)):
            assert np.linalg.norm(p - bowl_xy) <= BOWL_INNER_RADIUS - obj.footprint
        u = (p2 - p1) / np.linalg.norm(p2 - p1)
        met += np.linalg.norm(p2 - p1) < _half_extent(first, u, yaws[0]) + _half_extent(second, -u, yaws[1])
    assert met <= 0.08 * draws, met


@pytest.mark.slow
def test_the_right_arm_lets_go_of_the_letter_block_in_the_bowl(rig, tmp_path):
    # Trial 0 of the multi_arm suite (seed 0): the block's descent met the ball.
    trial = prepare_trial(rig, get_task("tidy_the_table"), seed=1527354261)
    result = run_episode(trial, make_policy("oracle", trial), tmp_path / "ep")
    rows = read_episode(tmp_path / "ep").steps
    right = [r for r in rows if r["arm"] == "right"]
    assert [r["token"] for r in right].count("RELEASE") == 2
    assert not [r for r in right if r["status"] == "not_reached"]
    assert result.success
