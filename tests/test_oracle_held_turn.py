"""The oracle's turn of a held object when the wrist limit leaves the carry
no path (agent/policies/oracle_held_turn.py), against a kinematic world
whose reach check models a wrist roll joint."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.actions import Unit
from showharness_drake.agent.policies import OraclePolicy
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.tasks import get_task
from showharness_drake.tasks.catalogue import OBJECTS
from test_oracle import DOWN, FRANKA_HAND, KinematicWorld, ReachLimitedWorld, play


WRIST_LIMIT_DEG = 105.0
SWING_GAIN = 2.0             # the toy arm's wrist turns twice the base's swing


def _wrist_roll_deg(X) -> float:
    """A wrist roll joint as the Piper's joint 6 behaves with the hand pointing
    down: it turns against the hand's yaw and with the base's swing."""
    yaw = RollPitchYaw(X.rotation()).yaw_angle() - RollPitchYaw(DOWN).yaw_angle()
    roll = np.degrees(SWING_GAIN * np.arctan2(X.translation()[1], X.translation()[0]) - yaw)
    return (roll + 180.0) % 360.0 - 180.0


class WristLimitedWorld(ReachLimitedWorld):
    """The reach check refuses a pose whose wrist roll is past WRIST_LIMIT_DEG;
    the grasp leaves the object `off_axis` metres along the jaws from the
    tool axis, so turning the hand swings it round the tool."""

    def __init__(self, task, seed, spec, off_axis=0.0):
        limit = lambda X: ("joint limit: test_joint6 would need %.1f deg" % _wrist_roll_deg(X)
                           if abs(_wrist_roll_deg(X)) > WRIST_LIMIT_DEG else "")
        super().__init__(task, seed, spec, limit)
        self.off_axis = off_axis

    def apply(self, action, step) -> None:
        if action.unit is Unit.GRASP:
            body = self.task.bodies[0]
            jaws = self.setpoint.rotation().matrix()[:, 0] * self.off_axis
            self.poses[body] = RigidTransform(jaws) @ self.poses[body]
        super().apply(action, step)


def _carries_into_the_wrist_limit(task, seed, spec) -> bool:
    """The unhindered oracle's wrist roll stays in range up to the grasp and
    is out of it where it lets go: no way round at that yaw."""
    world, rolls = KinematicWorld(task, seed, spec), []
    play(world, OraclePolicy.for_task(spec, task),
         lambda w, d: rolls.append((w.held is not None, _wrist_roll_deg(w.setpoint))))
    held = [r for h, r in rolls if h]
    return (all(abs(r) <= WRIST_LIMIT_DEG for h, r in rolls[:rolls.index((True, held[0]))])
            and abs(held[-1]) > WRIST_LIMIT_DEG)


@pytest.mark.parametrize("off_axis", [0.0, 0.015])
def test_a_carry_the_wrist_limit_leaves_no_path_turns_the_object_round(off_axis, name="banana_to_plate"):
    """As piper_sim banana_to_plate seed 77127: the grasp yaw leaves the wrist
    roll too little room for the carry and no way round the blocked cells;
    the oracle turns the held object by its grasp symmetry (back through the
    start yaw) and places it, where it used to give up."""
    spec, task = EmbodimentSpec(hand=FRANKA_HAND), get_task(name)
    seeds = [s for s in range(60) if _carries_into_the_wrist_limit(task, s, spec)][:4]
    body, plate = task.bodies[0], "plate::plate"
    turned = []
    for seed in seeds:
        world = WristLimitedWorld(task, seed, spec, off_axis)
        held_turns = []
        decisions = play(world, OraclePolicy.for_task(spec, task),
                         lambda w, d: held_turns.append(d.actions[0].unit)
                         if w.held and d.actions[0].is_rotation else None, limit=200)
        assert all("test_joint6" in r.reason for r in world.blocked)
        assert decisions[-1].actions[0].unit is Unit.DONE, (seed, decisions[-1].reasoning)
        assert "task complete" in decisions[-1].reasoning, (seed, decisions[-1].reasoning)
        assert not any("slipped" in d.reasoning for d in decisions), seed   # it turned with the hand
        if held_turns:     # one way round, by the grasp symmetry
            assert len(set(held_turns)) == 1, seed
            assert (len(held_turns) * spec.rotation_step_deg
                    == OBJECTS[body.split("::")[0]].grasp_symmetry_deg), seed
            turned.append(seed)
        placed = world.poses[body].translation()[:2] - world.poses[plate].translation()[:2]
        assert np.linalg.norm(placed) < 0.075, seed
    assert turned, f"no placement {seeds} needed the turn: the test checks nothing"
