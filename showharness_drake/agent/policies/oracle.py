"""The oracle: a privileged scripted expert that plays pick-and-place through
the same semantic units as any other policy.

It is handed simulator ground truth explicitly (Observation.privileged) and a
plan: one PickPlaceGoal, or a task's GoalPlan that names the next goal from
the scene (lift the cups left to right until the block shows; lay the
letters out in order). For each goal it plays a shortest unit sequence on
the step lattice (see lattice.py): turn the hand to the object's faces, move
over the object and descend onto it, GRASP, lift to a carry height, move over
the spot, lower the object onto the support surface, RELEASE, rise clear
(a goal with `hold_lift` instead lifts the object straight up and keeps it).
Sideways moves stay above everything else standing on the table (the goal's
obstacles). Coarse steps while far, fine steps for the last cell: adaptive
step falls out of the shortest sequence (`fine_only` plays every move at
the fine step instead, as the paper's fine-tuning demonstrations do, so
that a policy that always moves by one step can imitate it; it also leaves
the hand's yaw alone unless the task needs rotation, so its demonstrations
use P_min's nine units, as the paper's do). It re-plans
from the current setpoint and object poses at every decision, so an object
that moved is followed, and an empty grasp (fingers closed on nothing) or
an object that slipped out of the hand on the way is reopened and retried.

A unit the interpreter blocked or the arm did not follow is planned
around (oracle_blocked.py); the benchmark's shortest-steps count is the
plan played out on predicted poses (oracle_count.py).

Handed a FailureSchedule (injected_failures.py, `oracle:recover`), it plays
recovery demonstrations: now and then a grasp that misses on purpose or a
hand that opens during the carry, recovered through the same paths.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.math import RotationMatrix

from showharness_drake.actions import Unit, single
from showharness_drake.agent.policies.injected_failures import (
    MISSED_GRASP, SLIP, SLIP_LIFT_CELLS, FailureSchedule, miss_offset_cells)
from showharness_drake.agent.policies.lattice import NoPath
from showharness_drake.agent.policies.oracle_blocked import BlockedUnits, unit_for
from showharness_drake.agent.policies.oracle_count import MAX_GOALS, ShortestCount
from showharness_drake.agent.policies.oracle_held_turn import HeldTurn
from showharness_drake.agent.policies.oracle_place import RoomyPlace
from showharness_drake.agent.policy import Decision, Observation, Policy
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.tasks.task_types import GoalPlan, PickPlaceGoal

# The hand's geometry (pad centres and fingertips below the tool centre)
# comes from the embodiment's `hand`; these margins are the plan's own.
APPROACH_CLEARANCE = 0.01    # fingertips above the object top while moving sideways
CARRY_CLEARANCE = 0.012      # held object's bottom above the receptacle rim
PLACE_CLEARANCE = 0.01       # held object's bottom above the support surface at release
PLACE_SLACK = 0.004          # ... give or take this much
MAX_PRESS = 0.006            # a set-down presses the object at most this far into its support
CLEAR_HEIGHT = 0.016         # tool centre above the released object top (success wants 0.015)
EMPTY_GRASP_WIDTH = 0.01     # fingers closed this far: nothing between them
DROP_DISTANCE = 0.03         # held object this far from where it sat in the hand: dropped
MAX_GRASP_ATTEMPTS = 3


class OraclePolicy(BlockedUnits, HeldTurn, RoomyPlace, ShortestCount, Policy):
    name = "oracle"
    privileged = True

    def __init__(self, embodiment: EmbodimentSpec, goal: PickPlaceGoal | None = None, *,
                 plan: GoalPlan | None = None, fine_only: bool = False, align_yaw: bool = True,
                 failures: FailureSchedule | None = None):
        if abs(embodiment.coarse_step - 2 * embodiment.fine_step) > 1e-9:
            raise ValueError("the oracle plays on a lattice and needs coarse_step = 2 x fine_step")
        if not np.allclose(embodiment.R_E[:, 2], [0.0, 0.0, 1.0]):
            raise ValueError("the oracle needs semantic up to be motion-frame +z")
        if (goal is None) == (plan is None):
            raise ValueError("give the oracle one goal or a plan")
        self._plan = plan or (lambda poses, done: None if done else goal)
        self._spec = self.embodiment = embodiment
        self._R = embodiment.R_E
        self._f = embodiment.fine_step
        self._composites = embodiment.composite_moves
        self._fine_only = fine_only
        self._align_yaw = align_yaw     # turn the fingers to the object's faces before grasping
        self._failures = failures
        self.reset("", 0)

    @classmethod
    def for_task(cls, embodiment: EmbodimentSpec, task, fine_only: bool = False,
                 failures: FailureSchedule | None = None) -> "OraclePolicy":
        if not task.playable:
            raise ValueError(f"task {task.name!r} has no goal an oracle can play")
        # Fine-step demonstrations of a task that needs no rotation grasp at the
        # hand's yaw, so they teach no ROTATE unit (P_min's nine units).
        return cls(embodiment, plan=task.next_goal, fine_only=fine_only,
                   align_yaw=task.needs_rotation or not fine_only, failures=failures)

    def reset(self, task: str, seed: int) -> None:
        self._origin = None          # semantic position of lattice cell (0, 0, 0)
        self._done: tuple[PickPlaceGoal, ...] = ()
        self._goal: PickPlaceGoal | None = None
        self._started = False
        self._gave_up = False
        self._give_up_reason = ""
        self._pending = None         # (action, cell it leads to or None, turn sign) of the last unit
        self._undo: Decision | None = None   # takes back a unit the arm did not follow
        self._undoing = False        # the last unit was such a take-back
        self.shortest_steps: int | None = None
        if self._failures is not None:
            self._failures.reset(seed)
        self._through_grasp: list[int] = []
        self._start_goal()

    def _start_goal(self) -> None:
        self._phase = "approach"
        self._attempts = 0
        self._hold_offset = None     # tool-centre height above the held object's bottom
        self._held_xy = np.zeros(2)  # held object's centre minus the setpoint, horizontally
        self._placed_top = None      # where the released object's top comes to rest
        self._in_hand = None         # held object's centre minus the measured tool centre
        self._blocked_cells: dict[tuple, str] = {}   # cell -> why the arm could not take it
        self._blocked_turn = 0       # +1 / -1: turning that way to the grasp yaw was blocked
        self._blocked_units = 0
        self._turned = 0             # net ROTATE units toward the grasp yaw for this goal
        self._yaw_target = None      # net ROTATE units to make, once on the other way round
        # An injected failure for this goal (recovery demonstrations), and the
        # offset cell a missed grasp closes at.
        self._inject = self._failures.draw() if self._failures is not None else None
        self._miss = None
        self._lift_from = None       # lattice height the object was grasped at
        self._reset_held_turn()

    # -- lattice helpers ---------------------------------------------------------------
    def _cell(self, x_motion) -> tuple[int, int, int]:
        s = self._R.T @ np.asarray(x_motion)
        return tuple(int(v) for v in np.round((s - self._origin) / self._f))

    def _cell_up(self, height: float) -> int:
        """Lowest lattice height at or above `height` (semantic up is +z)."""
        return int(math.ceil((height - self._origin[2]) / self._f - 1e-9))

    def _targets(self, g: PickPlaceGoal, poses, hold_offset=None, held_xy=(0.0, 0.0)):
        X_obj = poses[g.object_body]
        floor = self._spec.table_floor
        grasp = X_obj @ np.asarray(g.grasp_point, dtype=float)
        grasp[2] = max(grasp[2] + self._spec.hand.pad_below_tcp, floor)
        centre = X_obj @ np.asarray(g.object_centre, dtype=float)
        top = centre[2] + g.object_half_height
        grasp_cell = list(self._cell(grasp))
        while self._origin[2] + grasp_cell[2] * self._f < floor - 1e-9:
            grasp_cell[2] += 1
        obstacle_tops = [poses[body].translation()[2] + height for body, height in g.obstacles]
        highest = max([top] + obstacle_tops)
        approach_guard = self._cell_up(highest + APPROACH_CLEARANCE
                                       + self._spec.hand.fingertip_below_tcp)
        hold = hold_offset if hold_offset is not None else (
            self._origin[2] + grasp_cell[2] * self._f - (centre[2] - g.object_half_height))
        spot = g.spot(poses)
        # Carry above the rim and the obstacles, then lower the object onto
        # the support surface before letting go: dropped from the rim, tall
        # or round objects topple or bounce out of place.
        carry_guard = self._cell_up(max([spot[2] + g.target_rim] + obstacle_tops)
                                    + CARRY_CLEARANCE + hold)
        place_cell = [*self._place_xy(g, poses, spot, held_xy), 0]
        # (The slack keeps a millimetre of tracking error in the measured hold
        # from moving the release a whole cell up.)
        if g.place_clearance is None:
            place_cell[2] = self._cell_up(spot[2] + PLACE_CLEARANCE + hold - PLACE_SLACK)
        else:   # set it down: the lattice height at or just below, pressing a little
            place_cell[2] = self._cell_up(spot[2] + g.place_clearance + hold) - 1
            # (A coarse lattice (2 cm) can put that cell a centimetre and more
            # under the support: the arm, stopped short, never lets go. Then
            # the cell above, a drop of a few millimetres.)
            if spot[2] + hold - (self._origin[2] + place_cell[2] * self._f) > MAX_PRESS:
                place_cell[2] += 1
        place_cell[2] = min(place_cell[2], carry_guard)
        return tuple(grasp_cell), approach_guard, tuple(place_cell), carry_guard

    def _yaw_units(self, g: PickPlaceGoal, poses, hand: RotationMatrix) -> int:
        """Signed number of ROTATE_CCW (about semantic z) to align the fingers'
        closing direction with the object's grasp axis (negative: ROTATE_CW)."""
        sym = g.grasp_symmetry_deg
        if sym <= 0 or not self._align_yaw:  # round objects: any yaw grasps
            return 0
        fingers = hand.matrix()[:, 1]
        faces = poses[g.object_body].rotation().matrix()[:, "xyz".index(g.grasp_axis)]
        error = math.degrees(math.atan2(faces[1], faces[0]) - math.atan2(fingers[1], fingers[0]))
        error = (error + sym / 2) % sym - sym / 2
        units = int(round(error / self._spec.rotation_step_deg))
        if self._yaw_target is not None:
            return self._yaw_target - self._turned
        if units and np.sign(units) == self._blocked_turn:
            # That way was blocked: the same grasp yaw the other way round.
            units = int(round((error - self._blocked_turn * sym) / self._spec.rotation_step_deg))
        return units

    def _subtask(self, g: PickPlaceGoal) -> str:
        """The stage being played, as the planner names one (`MOTION: target`):
        what a demonstration records for FT conditioning (train/conditioning.py)."""
        name = lambda body: body.split("::")[0].replace("_", " ")
        where = name(g.target_body) if g.target_body else "table"
        motion, target = {"transport": ("PLACE", where), "released": ("RETREAT", where)}.get(
            self._phase, ("GRASP", name(g.object_body)))
        return f"{motion}: {target}"

    def _rise_cells(self, z: float, top: float) -> int:
        return max(0, math.ceil((top + CLEAR_HEIGHT - z) / self._f - 1e-9))

    # -- the policy --------------------------------------------------------------------
    def decide(self, obs: Observation) -> Decision:
        if obs.privileged is None:
            raise ValueError("the oracle needs privileged state")
        setpoint = obs.proprio.ee_setpoint
        self._fingers = setpoint.rotation().matrix()[:2, 1]   # the closing direction
        if self._origin is None:
            self._origin = self._R.T @ setpoint.translation()
            self.shortest_steps = self._shortest_from_start(obs)
        if not self._started:
            self._started = True
            self._goal = self._plan(obs.privileged, self._done)
        self._note_blocked(obs)
        if self._undo is not None and not self._gave_up:
            decision, self._undo = self._undo, None
            self._pending, self._undoing = (decision.actions[0], None, 0), True
            return decision
        while self._goal is not None and not self._gave_up:
            try:
                decision = self._play(self._goal, obs)
            except NoPath as no_path:
                if self._phase == "transport" and self._begin_held_turn(self._goal,
                                                                        self._give_up_reason):
                    continue     # turn the object round, then plan the carry again
                self._gave_up = True
                self._give_up_reason = (f"no path around the blocked cells ({no_path}); last "
                                        f"block: {self._give_up_reason}")
                break
            if decision is not None:
                decision.info["subtask"] = self._subtask(self._goal)
                return decision
            # This goal is done: on to the next one the plan names.
            self._done += (self._goal,)
            self._start_goal()
            self._goal = (self._plan(obs.privileged, self._done)
                          if len(self._done) < MAX_GOALS else None)
        if not self._gave_up:
            return Decision((single(Unit.DONE),), "fine", "task complete")
        if self._give_up_reason:
            return Decision((single(Unit.DONE),), "fine",
                            f"give up: the arm cannot take the units this needs: {self._give_up_reason}")
        return Decision((single(Unit.DONE),), "fine", "grasp failed repeatedly")

    def _play(self, g: PickPlaceGoal, obs: Observation) -> Decision | None:
        """The next unit for goal `g`, or None once it is placed and the hand is clear."""
        poses = obs.privileged
        setpoint = obs.proprio.ee_setpoint
        p = self._cell(setpoint.translation())
        grasp, approach_guard, place, carry_guard = self._targets(
            g, poses, self._hold_offset, self._held_xy)

        if self._phase == "approach":
            yaw = self._yaw_units(g, poses, setpoint.rotation())
            if yaw and self._yaw_target is not None and p[2] < approach_guard:
                action = single(Unit.MV_UP)
                self._pending = (action, (p[0], p[1], p[2] + 1), 0)
                return Decision((action,), "fine", "up to turn the hand the other way round")
            if yaw and p[2] >= approach_guard:
                unit = Unit.ROTATE_CCW if yaw > 0 else Unit.ROTATE_CW
                action = single(unit, "z")
                self._pending = (action, None, 1 if yaw > 0 else -1)
                return Decision((action,), "fine", "align the fingers with the faces")
            # (Placed across the fingers once they are turned to the grasp yaw.)
            missing = (not yaw and self._inject == MISSED_GRASP
                       and self._missed_cell(g, grasp, poses, setpoint))
            move = self._next_move(p, self._miss if missing else grasp, approach_guard)
            if move is None:
                self._phase = "grasping"
                if missing:
                    self._failures.note(obs.step, MISSED_GRASP, len(self._done))
                    self._inject = None
                return _injected(Decision((single(Unit.GRASP),), "fine", "at the grasp pose"), missing)
            return _injected(self._move(p, move, "approach the object"), missing)
        if self._phase == "grasping":
            if obs.proprio.gripper_width < EMPTY_GRASP_WIDTH:
                return self._retry_empty_grasp()
            self._lift_from = p[2]
            centre = poses[g.object_body] @ np.asarray(g.object_centre, dtype=float)
            self._hold_offset = setpoint.translation()[2] - (centre[2] - g.object_half_height)
            self._in_hand = centre - obs.proprio.ee_pose.translation()
            if g.align_held_object or g.room is not None:
                self._held_xy = centre[:2] - setpoint.translation()[:2]
            if g.hold_lift is not None:   # straight up from here, and hold it there
                self._lift_cell = (p[0], p[1], p[2] + math.ceil(g.hold_lift / self._f - 1e-9))
            self._phase = "transport"
            self._held_turn = None       # (a turn cut short by a slip is not resumed)
            self._recount_from_grasp(obs)
            grasp, approach_guard, place, carry_guard = self._targets(
                g, poses, self._hold_offset, self._held_xy)
        if self._phase == "transport":
            centre = poses[g.object_body] @ np.asarray(g.object_centre, dtype=float)
            slip = centre - obs.proprio.ee_pose.translation() - self._in_hand
            if np.linalg.norm(slip) > DROP_DISTANCE:
                self._attempts += 1
                self._gave_up = self._attempts >= MAX_GRASP_ATTEMPTS
                self._phase = "approach"
                self._hold_offset, self._held_xy = None, np.zeros(2)
                return Decision((single(Unit.RELEASE),), "fine", "the object slipped out: go back for it",
                                info={"recovery": "lost_grasp"})
            if self._inject == SLIP and p[2] >= self._lift_from + SLIP_LIFT_CELLS:
                self._failures.note(obs.step, SLIP, len(self._done))
                self._inject = None
                return Decision((single(Unit.RELEASE),), "fine", "carry to the spot",
                                info={"injected": SLIP})
            if g.hold_lift is not None:
                place, carry_guard = self._lift_cell, self._lift_cell[2]
            turn = self._held_turn_unit(p, carry_guard)
            if turn is not None:
                return turn
            move = self._next_move(p, place, carry_guard)
            if move is None and g.hold_lift is not None:
                return None      # lifted: this goal ends with the object in the hand
            if move is None:
                self._phase = "released"
                # Judged from where the object will rest, not where it is
                # seen: an object that stays stuck to a finger must not
                # send the hand up forever.
                self._placed_top = g.spot(poses)[2] + 2 * g.object_half_height
                return Decision((single(Unit.RELEASE),), "fine", "over the spot")
            return self._move(p, move, "carry to the spot")
        # Released: rise clear of the object before anything moves sideways.
        rise = self._rise_cells(setpoint.translation()[2], self._placed_top)
        if rise:
            k = 2 if rise >= 2 and not self._fine_only else 1
            self._pending = (single(Unit.MV_UP), (p[0], p[1], p[2] + k), 0)
            return Decision((single(Unit.MV_UP),), "coarse" if k == 2 else "fine",
                            "rise clear of the object")
        return None

    def _missed_cell(self, g: PickPlaceGoal, grasp, poses, setpoint) -> bool:
        """Where an injected missed grasp closes: the grasp cell moved across
        the fingers (the side farther from everything else standing there,
        that the arm may take); False (and no injection) when neither side will do."""
        if self._miss is None:
            R = self._R
            offsets = miss_offset_cells(setpoint.rotation().matrix()[:2, 1], g.object_footprint,
                                        self._f, (R[:2, 0], R[:2, 1]))
            others = [poses[b].translation()[:2] for b, _ in g.obstacles]
            if g.target_body is not None:
                others.append(poses[g.target_body].translation()[:2])

            def room(cell):
                x = (self._R @ (self._origin + self._f * np.asarray(cell, dtype=float)))[:2]
                return min((float(np.linalg.norm(x - o)) for o in others), default=1.0)
            cells = [(grasp[0] + a, grasp[1] + b, grasp[2]) for a, b in offsets]
            cells = sorted((c for c in cells if self._allowed(c)), key=room, reverse=True)
            if not cells:
                self._inject = None
                return False
            self._miss = cells[0]
        if not self._allowed(self._miss):     # blocked on the way: no injection after all
            self._inject, self._miss = None, None
            return False
        return True

    def stats(self) -> dict | None:
        if self._failures is None:
            return None
        return {"injected_failures": list(self._failures.log)}

    def _move(self, p, move, why: str) -> Decision:
        d, k = move
        action = unit_for(d)
        self._pending = (action, (p[0] + d[0], p[1] + d[1], p[2] + d[2]), 0)
        return Decision((action,), "coarse" if k == 2 else "fine", why)


    def _retry_empty_grasp(self) -> Decision:
        """The fingers closed on nothing: open, go back, try again (up to
        MAX_GRASP_ATTEMPTS in all)."""
        self._attempts += 1
        self._phase = "approach"
        self._gave_up = self._attempts >= MAX_GRASP_ATTEMPTS
        return Decision((single(Unit.RELEASE),), "fine", "empty grasp: reopen and retry",
                        info={"recovery": "empty_grasp"})

def _injected(decision: Decision, missing: bool) -> Decision:
    """A unit of an injected missed grasp carries it in its info."""
    return dataclasses.replace(decision, info={"injected": MISSED_GRASP}) if missing else decision
