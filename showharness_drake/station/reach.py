"""Can the arm put its tool frame at a pose? Inverse kinematics on the control
plant (the arm alone, fingers welded), once per unit, so the interpreter can
block a unit the arm cannot reach, with the reason, instead of letting the
controller clip it silently.

With the arm's collision model (station/self_collision.py) a solution must
also keep the arm clear of itself: one that passes the arm through itself is
solved again with Drake's MinimumDistanceLowerBoundConstraint (the margin
apart), and the pose is blocked when no clear solution is found.

A failed check says why, by solving again with one requirement dropped:
  - a solution exists but passes the arm through itself: self-collision
    (the bodies that meet, and how near);
  - with the joint limits relaxed it solves: a joint would pass its limit
    (named, with the angle it would need);
  - with the orientation dropped it solves: the position is reachable but
    not with this orientation (the closest tilt found is given);
  - neither: the position is out of reach (the nearest TCP point found and
    its distance from the target are given).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve

from showharness_drake.station.self_collision import ArmCollisionModel


class Reach(NamedTuple):
    ok: bool
    q: np.ndarray | None     # the joint solution (within the margin-shrunk limits) when ok
    reason: str              # "" when ok


class ReachabilityCheck:
    def __init__(self, control_plant: MultibodyPlant, tool_frame: str, *,
                 position_tolerance: float = 1e-3, orientation_tolerance_deg: float = 1.0,
                 limit_margin_deg: float = 2.0, extra_seeds=(),
                 collision_model: ArmCollisionModel | None = None):
        """`extra_seeds`: joint vectors tried after the caller's seed (a home
        posture, say) before a target counts as unreachable; the optimizer is
        local and the seed picks the arm's configuration. `collision_model`:
        the same arm with its collision geometry (its joint vector is the
        control plant's); solutions then keep the arm clear of itself."""
        self._collision = collision_model
        if collision_model is None:
            self._plant = control_plant
            self._context = control_plant.CreateDefaultContext()
        else:
            _check_same_joints(control_plant, collision_model.plant)
            self._plant = collision_model.plant
            self._root_context = collision_model.diagram.CreateDefaultContext()
            self._context = self._plant.GetMyMutableContextFromRoot(self._root_context)
        plant = self._plant
        self._tool = plant.GetFrameByName(tool_frame)
        self._world = plant.world_frame()
        self._position_tolerance = position_tolerance
        self._orientation_tolerance = np.radians(orientation_tolerance_deg)
        margin = np.radians(limit_margin_deg)
        self._lower = plant.GetPositionLowerLimits()
        self._upper = plant.GetPositionUpperLimits()
        self._inner_lower = self._lower + margin
        self._inner_upper = self._upper - margin
        self._names = [""] * plant.num_positions()
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            for k in range(joint.num_positions()):
                self._names[joint.position_start() + k] = joint.name()
        self._extra_seeds = [np.asarray(s, float) for s in extra_seeds]
        for seed in self._extra_seeds:
            if seed.shape != (plant.num_positions(),):
                raise ValueError(f"extra_seeds: expected {plant.num_positions()} "
                                 f"joint positions, got {seed.shape}")

    def check(self, X_target: RigidTransform, q_seed, within=None) -> Reach:
        """`within`: (lower, upper) joint bounds a solution must also keep (a
        box around the held joints, say); the diagnosis of a failure ignores them."""
        q, colliding = self._search(X_target, q_seed, within)
        if q is not None:
            return Reach(True, q, "")
        if colliding is not None:
            return Reach(False, None, self._self_collision_reason(colliding))
        return Reach(False, None, self._diagnose(X_target, self._seeds(q_seed)))

    def solution(self, X_target: RigidTransform, q_seed, within=None) -> np.ndarray | None:
        """The joint solution nearest the seed, or None; `check` without the
        diagnosis (one solve per seed), for sweeps over many targets."""
        return self._search(X_target, q_seed, within)[0]

    @property
    def joint_names(self) -> list[str]:
        return list(self._names)

    def tool_pose(self, q) -> RigidTransform:
        """The tool frame's pose at joint positions `q` (forward kinematics)."""
        return self._tool_pose(np.asarray(q, float))

    def _search(self, X_target, q_seed, within=None):
        """(a clear solution or None, a solution that meets every requirement
        but the arm's clearance from itself, or None)."""
        lower, upper = self._inner_lower, self._inner_upper
        if within is not None:
            lower = np.maximum(lower, within[0])
            upper = np.minimum(upper, within[1])
            if np.any(lower > upper):
                return None, None
        colliding = None
        for seed in self._seeds(q_seed):
            # A seed outside the bounds (home, far from the held joints) starts at their edge.
            seed = np.clip(seed, lower, upper)
            q = self._solve(X_target, seed, limits=(lower, upper), orientation=True)
            if q is None:
                continue
            if self._clear(q, self._collision.margin if self._collision else 0.0):
                return q, None
            # The same pose with the arm held apart from itself, from the
            # colliding solution (nearest) and from the seed.
            for start in (q, seed):
                q_clear = self._solve(X_target, start, limits=(lower, upper), orientation=True,
                                      self_collision=True)
                # The solver meets the bound to its tolerance: accept 90 % of it.
                if q_clear is not None and self._clear(q_clear, 0.9 * self._collision.margin):
                    return q_clear, None
            colliding = colliding if colliding is not None else q
        return None, colliding

    def _clear(self, q, within: float) -> bool:
        if self._collision is None:
            return True
        return self._collision.closest_pair(self._root_context, q, within) is None

    def _self_collision_reason(self, q) -> str:
        a, b, distance = self._collision.closest_pair(self._root_context, q, self._collision.margin)
        how = (f"{a} and {b} {1000 * distance:.1f} mm apart" if distance > 0
               else f"{a} inside {b} by {-1000 * distance:.1f} mm")
        return (f"self-collision: the arm takes this pose only with {how} (it keeps "
                f"{1000 * self._collision.margin:.0f} mm)")

    def _seeds(self, q_seed) -> list[np.ndarray]:
        q_seed = np.asarray(q_seed, float)
        if q_seed.shape != (self._plant.num_positions(),):
            raise ValueError(f"q_seed: expected {self._plant.num_positions()} joint "
                             f"positions, got {q_seed.shape}")
        return [np.clip(q_seed, self._inner_lower, self._inner_upper)] + self._extra_seeds

    def _solve(self, X_target, seed, *, limits, orientation: bool,
               self_collision: bool = False):
        """The joint vector meeting the requested constraints nearest the seed, or
        None. `limits`: True (the margin-shrunk limits), False, or (lower, upper)."""
        ik = InverseKinematics(self._plant, self._context, with_joint_limits=False)
        if self_collision:
            margin = self._collision.margin
            ik.AddMinimumDistanceLowerBoundConstraint(margin, 10 * margin)
        q = ik.q()
        tol = np.full(3, self._position_tolerance)
        p = X_target.translation()
        ik.AddPositionConstraint(self._tool, np.zeros(3), self._world, p - tol, p + tol)
        if orientation:
            ik.AddOrientationConstraint(self._world, X_target.rotation(), self._tool,
                                        RotationMatrix(), self._orientation_tolerance)
        if limits is True:
            limits = (self._inner_lower, self._inner_upper)
        if limits is not False:
            ik.prog().AddBoundingBoxConstraint(limits[0], limits[1], q)
        ik.prog().AddQuadraticErrorCost(np.eye(len(seed)), seed, q)
        ik.prog().SetInitialGuess(q, seed)
        result = Solve(ik.prog())
        if not result.is_success():
            return None
        solution = result.GetSolution(q)
        return solution if self._meets(solution, X_target, orientation) else None

    def _meets(self, q, X_target, orientation: bool) -> bool:
        # The solver's own success flag allows its feasibility tolerance; the
        # unit needs the tolerances stated here.
        X = self._tool_pose(q)
        slack = 1.01
        if np.max(np.abs(X.translation() - X_target.translation())) > slack * self._position_tolerance:
            return False
        return not orientation or self._angle(X, X_target) <= slack * self._orientation_tolerance

    def _tool_pose(self, q) -> RigidTransform:
        self._plant.SetPositions(self._context, q)
        return self._tool.CalcPoseInWorld(self._context)

    @staticmethod
    def _angle(X_a: RigidTransform, X_b: RigidTransform) -> float:
        return abs((X_a.rotation().inverse() @ X_b.rotation()).ToAngleAxis().angle())

    def _diagnose(self, X_target, seeds) -> str:
        for seed in seeds:
            q = self._solve(X_target, seed, limits=False, orientation=True)
            if q is not None:
                past = [f"{self._names[i]} would need {np.degrees(q[i]):.1f} deg, past its "
                        f"limits [{np.degrees(self._lower[i]):.0f}, "
                        f"{np.degrees(self._upper[i]):.0f}] deg less a "
                        f"{np.degrees(self._inner_lower[i] - self._lower[i]):.0f} deg margin"
                        for i in range(len(q))
                        if not self._inner_lower[i] <= q[i] <= self._inner_upper[i]]
                return "joint limit: " + "; ".join(past)
        for seed in seeds:
            q = self._solve(X_target, seed, limits=True, orientation=False)
            if q is not None:
                tilt = np.degrees(self._angle(self._tool_pose(q), X_target))
                return (f"orientation: the position is reachable, but the tool "
                        f"orientation is {tilt:.1f} deg from the one asked for "
                        f"in the solution found (tolerance "
                        f"{np.degrees(self._orientation_tolerance):.1f} deg)")
        nearest = self._nearest_position(X_target.translation(), seeds[0])
        gap = np.linalg.norm(nearest - X_target.translation())
        return (f"out of reach: the nearest tool position found is {gap * 100:.1f} cm "
                f"from the target, at ({nearest[0]:.3f}, {nearest[1]:.3f}, "
                f"{nearest[2]:.3f}) m")

    def _nearest_position(self, p_target, seed) -> np.ndarray:
        ik = InverseKinematics(self._plant, self._context, with_joint_limits=False)
        q = ik.q()
        ik.AddPositionCost(self._world, p_target, self._tool, np.zeros(3), np.eye(3))
        ik.prog().AddBoundingBoxConstraint(self._inner_lower, self._inner_upper, q)
        ik.prog().SetInitialGuess(q, seed)
        result = Solve(ik.prog())
        return self._tool_pose(result.GetSolution(q)).translation()


def _check_same_joints(control_plant: MultibodyPlant, collision_plant: MultibodyPlant) -> None:
    def joints(plant):
        return [plant.get_joint(i).name() for i in plant.GetJointIndices()
                if plant.get_joint(i).num_positions()]
    if joints(control_plant) != joints(collision_plant):
        raise ValueError(f"collision_model: its joints {joints(collision_plant)} are not the "
                         f"control plant's {joints(control_plant)}")
