"""The oracle's decisions against a kinematic world: the setpoint moves exactly
as the interpreter grounds each unit, a grasped object rides with the hand,
and the test decides what goes wrong (an object slipping out on the way)."""

import dataclasses

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.actions import Unit
from showharness_drake.agent.execution import judge_motion
from showharness_drake.agent.policies import OraclePolicy
from showharness_drake.agent.policy import HistoryEntry, Observation, Proprioception
from showharness_drake.embodiment import EmbodimentSpec, HandGeometry
from showharness_drake.interpreter import ground
from showharness_drake.scenario import DecisionConfig
from showharness_drake.tasks import get_task
from showharness_drake.tasks.catalogue import OBJECTS, RECEPTACLES
from showharness_drake.tasks.layout import resting_pose

DOWN = RollPitchYaw(np.pi, 0, 0)


class KinematicWorld:
    def __init__(self, task, seed, spec):
        self.task, self.spec = task, spec
        self.poses = task.sample_placement(np.random.default_rng(seed))
        self.setpoint = RigidTransform(DOWN, [0.45, 0.0, 0.30])
        self.axis = self.setpoint.rotation().matrix()[:, 2].copy()
        self.width, self.held, self.step = spec.gripper_open_width, None, 0

    def observe(self) -> Observation:
        proprio = Proprioception(ee_pose=self.setpoint, ee_setpoint=self.setpoint,
                                 gripper_width=self.width, gripper_closed=self.held is not None,
                                 joint_positions=np.zeros(7), wrench=np.zeros(6))
        return Observation(step=self.step, time=0.3 * self.step, task=self.task.instruction,
                           images={}, proprio=proprio, history=(), privileged=dict(self.poses))

    def apply(self, action, step) -> None:
        self.step += 1
        if action.unit is Unit.GRASP:
            body, obj = self.task.bodies[0], OBJECTS[self.task.bodies[0].split("::")[0]]
            grasp = self.poses[body] @ np.asarray(obj.grasp_point)
            if np.linalg.norm(grasp - (self.setpoint.translation() - [0, 0, 0.005])) < 0.02:
                self.held = (body, self.setpoint.inverse() @ self.poses[body])
                self.width = 0.04
            else:
                self.width = 0.0
        elif action.unit is Unit.RELEASE:
            self.width = self.spec.gripper_open_width
            if self.held:
                self.set_down(self.held[0])
            self.held = None
        elif action.is_move or action.is_rotation:
            amount = step if action.is_move else self.spec.rotation_step_deg
            self.setpoint, _ = ground(self.spec, self.setpoint, action, amount, self.axis)
            if self.held:
                self.poses[self.held[0]] = self.setpoint @ self.held[1]

    def set_down(self, body) -> None:
        """The object drops straight down onto the plate or the table."""
        obj, rec = OBJECTS[body.split("::")[0]], RECEPTACLES["plate"]
        X = self.poses[body]
        over = np.linalg.norm(X.translation()[:2] - self.poses[rec.body].translation()[:2])
        support = rec.surface if over < rec.radius else 0.0
        self.poses[body] = resting_pose(obj, X.translation()[:2],
                                        RollPitchYaw(X.rotation()).yaw_angle(), support)


def play(world, oracle, on_step=lambda world, decision: None, limit=80):
    decisions = []
    while len(decisions) < limit:
        decision = oracle.decide(world.observe())
        decisions.append(decision)
        if decision.actions[0].unit is Unit.DONE:
            break
        on_step(world, decision)
        world.apply(decision.actions[0], world.spec.step_for(decision.step))
    return decisions


FRANKA_HAND = HandGeometry(pad_below_tcp=0.005, fingertip_below_tcp=0.02)


def test_oracle_plays_the_shortest_sequence_in_a_kinematic_world():
    spec, task = EmbodimentSpec(hand=FRANKA_HAND), get_task("block_to_plate")
    world = KinematicWorld(task, 4, spec)
    oracle = OraclePolicy.for_task(spec, task)
    decisions = play(world, oracle)
    assert decisions[-1].actions[0].unit is Unit.DONE
    assert len(decisions) - 1 == oracle.shortest_steps
    block = world.poses["block::block"].translation()
    assert np.linalg.norm(block[:2] - world.poses["plate::plate"].translation()[:2]) < 0.075


class SlidingGrasp(KinematicWorld):
    """The object slides `slide` metres up or down between the closing fingers,
    as a real grasp leaves it a little off the grasp cell's prediction."""

    def __init__(self, task, seed, spec, slide):
        super().__init__(task, seed, spec)
        self.slide = slide

    def apply(self, action, step) -> None:
        if action.unit is Unit.GRASP:
            body = self.task.bodies[0]
            self.poses[body] = RigidTransform([0.0, 0.0, self.slide]) @ self.poses[body]
        super().apply(action, step)


@pytest.mark.parametrize("slide", [-0.009, -0.006, -0.003, 0.003, 0.006, 0.009])
def test_the_shortest_count_follows_the_measured_hold_so_no_episode_beats_it(slide):
    # A hold a few millimetres off the prediction moves the place and carry
    # heights a whole cell: the count is redone from the first grasp.
    spec, task = EmbodimentSpec(hand=FRANKA_HAND), get_task("block_to_plate")
    for seed in range(4):
        oracle = OraclePolicy.for_task(spec, task)
        decisions = play(SlidingGrasp(task, seed, spec, slide), oracle)
        assert decisions[-1].actions[0].unit is Unit.DONE
        assert len(decisions) - 1 == oracle.shortest_steps, (seed, slide)


def test_the_fine_only_oracle_moves_by_the_fine_step_alone_and_still_places_the_block():
    spec, task = EmbodimentSpec(hand=FRANKA_HAND), get_task("block_to_plate")
    mixed = play(KinematicWorld(task, 4, spec), OraclePolicy.for_task(spec, task))
    world = KinematicWorld(task, 4, spec)
    fine = play(world, OraclePolicy.for_task(spec, task, fine_only=True), limit=160)
    assert any(d.step == "coarse" for d in mixed if d.actions[0].is_move)
    moves = [d for d in fine if d.actions[0].is_move]
    assert moves and all(d.step == "fine" for d in moves)
    assert fine[-1].actions[0].unit is Unit.DONE and "task complete" in fine[-1].reasoning
    # A shortest fine-step sequence, and its count is the one reported.
    oracle = OraclePolicy.for_task(spec, task, fine_only=True)
    assert len(play(KinematicWorld(task, 4, spec), oracle, limit=160)) - 1 == oracle.shortest_steps
    travel = lambda ds: sum(2 if d.step == "coarse" else 1 for d in ds if d.actions[0].is_move)
    assert len(moves) == travel(mixed)
    block = world.poses["block::block"].translation()
    assert np.linalg.norm(block[:2] - world.poses["plate::plate"].translation()[:2]) < 0.075


def test_the_fine_only_oracle_plans_round_a_blocked_cell_one_cell_at_a_time():
    spec, task = EmbodimentSpec(hand=FRANKA_HAND), get_task("block_to_plate")
    world = _world_with_a_wall_across_the_carry(task, 4, spec)
    decisions = play(world, OraclePolicy.for_task(spec, task, fine_only=True), limit=200)
    assert world.blocked, "the wall was never hit: the test checks nothing"
    assert decisions[-1].actions[0].unit is Unit.DONE and "task complete" in decisions[-1].reasoning
    assert all(d.step == "fine" for d in decisions if d.actions[0].is_move)
    assert len(set(world.blocked_from)) == len(world.blocked_from) <= 3, world.blocked_from
    block = world.poses["block::block"].translation()
    assert np.linalg.norm(block[:2] - world.poses["plate::plate"].translation()[:2]) < 0.075


def test_an_object_that_slips_out_on_the_way_is_fetched_again():
    spec, task = EmbodimentSpec(hand=FRANKA_HAND), get_task("block_to_plate")
    world = KinematicWorld(task, 4, spec)
    carried = []

    def slip_once(world, decision):
        if world.held and decision.actions[0].is_move:
            carried.append(decision)
            if len(carried) == 4:   # four units into the carry, the block falls out
                body = world.held[0]
                world.held, world.width = None, 0.0
                world.set_down(body)

    decisions = play(world, OraclePolicy.for_task(spec, task), slip_once)
    tokens = [d.actions[0].token for d in decisions]
    assert tokens.count("GRASP") == 2 and tokens[-1] == "DONE"
    slipped = next(d for d in decisions if "slipped" in d.reasoning)
    assert slipped.actions[0].unit is Unit.RELEASE
    block = world.poses["block::block"].translation()
    assert np.linalg.norm(block[:2] - world.poses["plate::plate"].translation()[:2]) < 0.075


class ReachLimitedWorld(KinematicWorld):
    """The kinematic world with an arm that cannot take some poses: the
    interpreter's reach check (ground's `unreachable`) blocks units into them,
    and the observation's history carries the blocked result, as the
    DecisionSystem's does."""

    def __init__(self, task, seed, spec, unreachable):
        super().__init__(task, seed, spec)
        self.unreachable, self.history, self.blocked, self.blocked_from = unreachable, (), [], []

    def observe(self) -> Observation:
        return dataclasses.replace(super().observe(), history=self.history)

    def apply(self, action, step) -> None:
        if action.is_move or action.is_rotation:
            amount = step if action.is_move else self.spec.rotation_step_deg
            _, result = ground(self.spec, self.setpoint, action, amount, self.axis,
                               unreachable=self.unreachable)
            self.history += (HistoryEntry(self.step, action, result),)
            if result.blocked:
                self.blocked.append(result)
                self.blocked_from.append((tuple(np.round(self.setpoint.translation(), 4)),
                                          result.commanded_translation, result.token))
                self.step += 1
                return
        else:
            self.history += (HistoryEntry(self.step, action, None),)
        super().apply(action, step)


def _first_carry_cell(task, seed, spec):
    """The first cell the unhindered oracle carries the block into sideways."""
    world = KinematicWorld(task, seed, spec)
    held_moves = []
    play(world, OraclePolicy.for_task(spec, task),
         lambda w, d: held_moves.append(w.setpoint.translation().copy())
         if w.held and d.actions[0].is_move else None)
    return held_moves


def _world_with_a_wall_across_the_carry(task, seed, spec):
    """The arm cannot take one cell column across the straight carry path,
    from the carry height down (over it or round it are free)."""
    carry = _first_carry_cell(task, seed, spec)
    start, end = carry[1], carry[-1]
    wall = start + 0.5 * (end - start)

    def unreachable(X):
        p = X.translation()
        on_wall = (abs(p[0] - wall[0]) < 0.011 and abs(p[1] - wall[1]) < 0.011
                   and p[2] <= start[2] + 0.011)
        return "joint limit: test_joint would need 200 deg" if on_wall else ""

    return ReachLimitedWorld(task, seed, spec, unreachable)


def test_a_blocked_unit_is_planned_around_not_repeated():
    spec, task = EmbodimentSpec(hand=FRANKA_HAND), get_task("block_to_plate")
    unhindered = play(KinematicWorld(task, 4, spec), OraclePolicy.for_task(spec, task))
    world = _world_with_a_wall_across_the_carry(task, 4, spec)
    decisions = play(world, OraclePolicy.for_task(spec, task))
    assert world.blocked, "the wall was never hit: the test checks nothing"
    assert decisions[-1].actions[0].unit is Unit.DONE
    assert "task complete" in decisions[-1].reasoning
    # Each blocked unit was tried once, then a way round it.
    assert len(set(world.blocked_from)) == len(world.blocked_from) <= 3, world.blocked_from
    assert len(decisions) <= len(unhindered) + 4
    block = world.poses["block::block"].translation()
    assert np.linalg.norm(block[:2] - world.poses["plate::plate"].translation()[:2]) < 0.075


def test_the_oracle_gives_up_with_the_reason_when_nothing_is_reachable():
    spec, task = EmbodimentSpec(hand=FRANKA_HAND), get_task("block_to_plate")
    carry = _first_carry_cell(task, 4, spec)
    # Once holding the block, no sideways unit is possible at any height.
    world = None

    def unreachable(X):
        moved = np.linalg.norm(X.translation()[:2] - world.setpoint.translation()[:2]) > 1e-6
        return "joint limit: piper_joint6 would need -131.0 deg" if world.held and moved else ""

    world = ReachLimitedWorld(task, 4, spec, unreachable)
    decisions = play(world, OraclePolicy.for_task(spec, task), limit=200)
    assert carry and world.blocked
    last = decisions[-1]
    assert last.actions[0].unit is Unit.DONE
    assert "give up" in last.reasoning and "piper_joint6 would need -131.0 deg" in last.reasoning
    # Bounded: never the same blocked unit to the step cap (8 blocked units,
    # the block turned round in the hand once, 8 more).
    turns = [d for d in decisions if d.actions[0].is_rotation and "turn the object round" in d.reasoning]
    assert len(turns) == 90 / spec.rotation_step_deg
    assert len(world.blocked) <= 16 and len(decisions) < 80


def test_a_blocked_turn_goes_the_other_way_round():
    spec, task = EmbodimentSpec(hand=FRANKA_HAND), get_task("block_to_plate")
    seed, first = next(
        (s, d.actions[0].unit) for s in range(40)
        for d in play(KinematicWorld(task, s, spec), OraclePolicy.for_task(spec, task))
        if d.actions[0].is_rotation)
    blocked_sign = 1 if first is Unit.ROTATE_CCW else -1
    world = None

    def unreachable(X):
        # Every turn the first way (about the vertical) is blocked.
        before = RollPitchYaw(world.setpoint.rotation()).yaw_angle()
        turn = (RollPitchYaw(X.rotation()).yaw_angle() - before + np.pi) % (2 * np.pi) - np.pi
        return "joint limit: test_joint6 would need 130 deg" if turn * blocked_sign > 1e-6 else ""

    world = ReachLimitedWorld(task, seed, spec, unreachable)
    decisions = play(world, OraclePolicy.for_task(spec, task), limit=200)
    turns = [d.actions[0].unit for d in decisions if d.actions[0].is_rotation]
    assert len(world.blocked) == 1 and turns[0] is first
    assert turns[1:] and all(t is not first for t in turns[1:])
    assert decisions[-1].actions[0].unit is Unit.DONE and "task complete" in decisions[-1].reasoning


def test_a_wrist_out_of_range_after_turning_takes_the_grasp_yaw_the_other_way_round():
    spec, task = EmbodimentSpec(hand=FRANKA_HAND), get_task("block_to_plate")
    seed, first = next(
        (s, d.actions[0].unit) for s in range(40)
        for d in play(KinematicWorld(task, s, spec), OraclePolicy.for_task(spec, task))
        if d.actions[0].is_rotation)
    sign = 1 if first is Unit.ROTATE_CCW else -1
    world = None

    def unreachable(X):
        # Turned the first way from the start, the wrist has no room for
        # sideways moves (as the Piper's joint 6 near its limit).
        yaw = RollPitchYaw(X.rotation()).yaw_angle() - RollPitchYaw(DOWN).yaw_angle()
        yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
        sideways = np.linalg.norm(X.translation()[:2] - world.setpoint.translation()[:2]) > 1e-6
        return ("joint limit: test_joint6 would need 121.0 deg"
                if sideways and yaw * sign > np.radians(1) else "")

    world = ReachLimitedWorld(task, seed, spec, unreachable)
    decisions = play(world, OraclePolicy.for_task(spec, task), limit=200)
    turns = [d.actions[0].unit for d in decisions if d.actions[0].is_rotation]
    assert world.blocked and turns[0] is first
    # Back through the start and on to the same grasp yaw 90 deg the other way.
    assert turns.count(first) * 15 < 90 and len(turns) - turns.count(first) >= 90 / 15
    assert decisions[-1].actions[0].unit is Unit.DONE and "task complete" in decisions[-1].reasoning
    block = world.poses["block::block"].translation()
    assert np.linalg.norm(block[:2] - world.poses["plate::plate"].translation()[:2]) < 0.075


def test_fine_step_demonstrations_of_plain_pick_and_place_use_no_rotation():
    """oracle:fine demonstrates with P_min's nine units unless the task needs
    rotation: it grasps at the hand's yaw, where the oracle would turn first."""
    from showharness_drake.agent.minimal_prompt import BASE_ACTIONS
    spec = EmbodimentSpec(hand=FRANKA_HAND)
    for name in ("block_to_plate", "banana_to_plate"):
        task = get_task(name)
        for seed in (0, 1, 2, 3):
            turned = play(KinematicWorld(task, seed, spec), OraclePolicy.for_task(spec, task),
                          limit=160)
            fine = play(KinematicWorld(task, seed, spec),
                        OraclePolicy.for_task(spec, task, fine_only=True), limit=160)
            units = {d.actions[0].token for d in fine}
            assert units <= set(BASE_ACTIONS), (name, seed, units - set(BASE_ACTIONS))
            assert "task complete" in fine[-1].reasoning
            if seed == 0:   # these placements need a turn when the oracle aligns the yaw
                assert any(d.actions[0].is_rotation for d in turned), name
    # A task that needs rotation still gets its turns at the fine step.
    task = get_task("carrot_grasp_90")
    fine = play(KinematicWorld(task, 0, spec), OraclePolicy.for_task(spec, task, fine_only=True),
                limit=200)
    assert any(d.actions[0].is_rotation for d in fine)


class StallingWorld(KinematicWorld):
    """The kinematic world with an arm that does not follow setpoints inside
    `stalls(X)`: the setpoint moves, the tool stays, and the history carries
    the DecisionSystem's judgement of it (agent/execution.py: not_reached)."""

    def __init__(self, task, seed, spec, stalls, fraction=0.0):
        """`fraction`: how far toward such a setpoint the tool gets."""
        super().__init__(task, seed, spec)
        self.stalls, self.history, self.measured = stalls, (), self.setpoint
        self.fraction = fraction
        self.not_reached = []   # (the unit, the setpoint the next decision saw)

    def observe(self) -> Observation:
        obs = super().observe()
        return dataclasses.replace(obs, history=self.history, proprio=dataclasses.replace(
            obs.proprio, ee_pose=self.measured))

    def apply(self, action, step) -> None:
        before = self.measured
        if action.is_move or action.is_rotation:
            amount = step if action.is_move else self.spec.rotation_step_deg
            setpoint, result = ground(self.spec, self.setpoint, action, amount, self.axis)
            if self.stalls(setpoint):
                self.measured = RigidTransform(before.rotation(), before.translation() + self.fraction
                                               * (setpoint.translation() - before.translation()))
            else:
                self.measured = setpoint
            result = judge_motion(self.spec, action, result, before, self.measured, setpoint,
                                  DecisionConfig(), 1.5)
            if result.not_reached:
                self.not_reached.append(action.token)
        else:
            result = None
        self.history += (HistoryEntry(self.step, action, result),)
        super().apply(action, step)
        if self.held:   # the object is where the hand is
            self.poses[self.held[0]] = self.measured @ self.held[1]


def test_a_unit_the_arm_did_not_follow_is_taken_back_and_planned_around():
    spec, task = EmbodimentSpec(hand=FRANKA_HAND), get_task("block_to_plate")
    carry = _first_carry_cell(task, 4, spec)
    start, end = carry[1], carry[-1]
    wall = start + 0.5 * (end - start)

    def stalls(X):
        p = X.translation()
        return abs(p[0] - wall[0]) < 0.011 and abs(p[1] - wall[1]) < 0.011 and p[2] <= start[2] + 0.011

    world = StallingWorld(task, 4, spec, stalls)
    seen = []

    def on_step(w, decision):
        stalled = np.linalg.norm(w.measured.translation() - w.setpoint.translation()) > 1e-6
        seen.append((stalled, decision))

    decisions = play(world, OraclePolicy.for_task(spec, task), on_step)
    assert world.not_reached, "the arm never stalled: the test checks nothing"
    # A stalled unit is taken back at once (the setpoint returns to the arm),
    # and the oracle never plays on from a setpoint the arm is not at.
    assert all(d.reasoning.startswith("take back") == stalled for stalled, d in seen), [
        (stalled, d.actions[0].token, d.reasoning) for stalled, d in seen]
    assert decisions[-1].actions[0].unit is Unit.DONE and "task complete" in decisions[-1].reasoning
    # Each stalled cell was tried once, then a way round it (the take-backs
    # are not_reached too: the arm did not move for them).
    stalled_units = sum(stalled for stalled, _ in seen)
    assert 1 <= stalled_units <= 3 and len(world.not_reached) == 2 * stalled_units
    # It released where the arm was: the block is on the plate.
    block = world.poses["block::block"].translation()
    assert np.linalg.norm(block[:2] - world.poses["plate::plate"].translation()[:2]) < 0.075


@pytest.mark.parametrize("fraction", [0.0, 0.5])
def test_an_arm_that_stalls_on_every_move_ends_the_goal_with_the_reason(fraction):
    spec, task = EmbodimentSpec(hand=FRANKA_HAND), get_task("block_to_plate")
    world = None

    def stalls(X):   # once holding the block, the arm makes no move whole
        return world.held is not None

    world = StallingWorld(task, 4, spec, stalls, fraction)
    decisions = play(world, OraclePolicy.for_task(spec, task), limit=100)
    last = decisions[-1]
    assert last.actions[0].unit is Unit.DONE and "give up" in last.reasoning
    assert "not reached" in last.reasoning
    if fraction:   # stopped half way back too: the unit and its take-back, then it stops
        assert len(world.not_reached) == 2, world.not_reached
    else:          # back where it was after each take-back: bounded like blocked units
        assert len(world.not_reached) <= 2 * 8 and len(decisions) < 60
