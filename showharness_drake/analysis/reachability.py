"""Reachability of the semantic workspace: Drake's InverseKinematics at every
cell of the workspace box's lattice (the fine step, or every `stride`-th
point of it), with the joint limits and the tool's approach axis within the
embodiment's max tilt of its home direction, no self-collision
(MinimumDistanceLowerBoundConstraint on the arm's own collision geometry),
pulled toward the home orientation (what the translation units keep). Each
reached cell gets its joint-limit margin and the smallest singular value of
the tool Jacobian (how far from a singularity); an unreached one is solved
again without the collision constraint to say whether self-collision is what
blocks it. Unreached and near-singular cells are listed, with the largest box
inside the lattice that holds none of them. Objects, the table and a second
arm are not in the model: only the arm against itself.
"""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np
from pydrake.math import RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.solvers import Solve

from showharness_drake.analysis.closed_loop import tool_pose
from showharness_drake.analysis.criteria import Criteria
from showharness_drake.analysis.operating_points import reachable_box
from showharness_drake.scenario import ArmConfig, Scenario
from showharness_drake.station.arm_models import make_collision_model

POSITION_TOLERANCE = 1e-3   # m, as the units' own reach check (station/reach.py)


@dataclasses.dataclass
class CellReach:
    index: list[int]
    position: list[float]
    reached: bool
    # Unreached: "self-collision" (reachable with the arm passing through
    # itself) or "out of reach" (not even then, within the tilt and limits).
    reason: str = ""
    tilt_deg: float = float("nan")              # approach axis from its home direction
    joint_margin_deg: float = float("nan")      # nearest joint limit
    tightest_joint: str = ""
    min_singular_value: float = float("nan")    # of the 6 x n tool Jacobian


@dataclasses.dataclass
class ReachResult:
    arm: str
    box_min: list[float]
    box_max: list[float]
    fine_step: float
    stride: int
    max_tilt_deg: float
    shape: list[int]              # lattice points per axis
    cells: list[CellReach]
    suggested_box: dict | None    # {"min", "max", "cells"} or None when no cell is usable
    criteria: dict
    seconds: float

    def usable(self, cell: CellReach) -> bool:
        return cell.reached and cell.min_singular_value >= self.criteria["min_singular_value"]

    @property
    def reachable_fraction(self) -> float:
        return sum(c.reached for c in self.cells) / len(self.cells)

    @property
    def usable_fraction(self) -> float:
        return sum(self.usable(c) for c in self.cells) / len(self.cells)

    @property
    def passed(self) -> bool:
        return (self.reachable_fraction >= self.criteria["min_reachable_fraction"] - 1e-12
                and self.usable_fraction >= self.criteria["min_usable_fraction"] - 1e-12)

    def verdict(self) -> str:
        head = "PASS" if self.passed else "FAIL"
        unreached = sum(not c.reached for c in self.cells)
        collisions = sum(c.reason == "self-collision" for c in self.cells)
        singular = sum(c.reached and not self.usable(c) for c in self.cells)
        reached = [c for c in self.cells if c.reached]
        margin = min((c.joint_margin_deg for c in reached), default=float("nan"))
        sigma = min((c.min_singular_value for c in reached), default=float("nan"))
        text = (f"{head} reach [{self.arm}]: {100 * self.reachable_fraction:.1f}% of "
                f"{len(self.cells)} cells reached ({self.stride * self.fine_step * 100:.0f} cm "
                f"lattice), {unreached} unreached ({collisions} by self-collision), {singular} near "
                f"a singularity; smallest joint "
                f"margin {margin:.1f} deg, smallest singular value {sigma:.3f}")
        if self.suggested_box and self.suggested_box["cells"] < len(self.cells):
            box = self.suggested_box
            text += (f"; suggested box min {_vec(box['min'])} max {_vec(box['max'])}")
        return text


def _vec(values) -> str:
    return "[" + ", ".join(f"{v:.2f}" for v in values) + "]"


def lattice_axes(low, high, step: float, stride: int) -> list[np.ndarray]:
    """Points low, low + stride*step, ... up to high on each axis (high itself
    when the box spans a whole number of steps)."""
    spacing = step * stride
    return [lo + spacing * np.arange(int(np.floor((hi - lo) / spacing + 1e-9)) + 1)
            for lo, hi in zip(low, high)]


class _Solver:
    def __init__(self, scenario: Scenario, arm: ArmConfig):
        # The interpreter's reach check keeps the arm clear of itself with
        # the same model and margin.
        self.collision = make_collision_model(scenario, arm)
        self.plant = plant = self.collision.plant
        self.root_context = self.collision.diagram.CreateDefaultContext()  # the geometry queries need it
        self.context = plant.GetMyMutableContextFromRoot(self.root_context)
        self.tool = plant.GetFrameByName(arm.tcp_frame)
        self.home = np.asarray(arm.home, float)
        X_home = tool_pose(plant, arm.tcp_frame, self.home)
        self.R_home = X_home.rotation()
        self.axis_home = X_home.rotation().matrix()[:, 2]   # the approach axis, as the interpreter's
        self.max_tilt = np.radians(arm.embodiment.max_tilt_deg)
        self.lower = plant.GetPositionLowerLimits()
        self.upper = plant.GetPositionUpperLimits()
        self.names = [""] * plant.num_positions()
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            for k in range(joint.num_positions()):
                self.names[joint.position_start() + k] = joint.name()

    def reach(self, p, seeds) -> np.ndarray | str:
        """A joint solution for the tool at p, or why there is none. Solved
        without the collision constraint first (its distance queries make a
        solve slower, and most cells are far from self-collision); a solution
        that passes the arm through itself is solved again with it."""
        for seed in seeds:
            q = self.solve(p, seed, collision=False)
            if q is not None:
                break
        else:
            return "out of reach"
        if self.clear(q):
            return q
        for seed in [q] + [s for s in seeds if self.clear(s)]:
            q_clear = self.solve(p, seed, collision=True)
            if q_clear is not None:
                return q_clear
        return "self-collision"

    def clear(self, q) -> bool:
        return self.collision.closest_pair(self.root_context, q, self.collision.margin) is None

    def solve(self, p, seed, *, collision: bool) -> np.ndarray | None:
        plant, world = self.plant, self.plant.world_frame()
        ik = InverseKinematics(plant, self.context, with_joint_limits=True)
        q = ik.q()
        tol = np.full(3, POSITION_TOLERANCE)
        ik.AddPositionConstraint(self.tool, np.zeros(3), world, p - tol, p + tol)
        ik.AddAngleBetweenVectorsConstraint(world, self.axis_home, self.tool,
                                            np.array([0.0, 0.0, 1.0]), 0.0, self.max_tilt)
        if collision:
            margin = self.collision.margin
            ik.AddMinimumDistanceLowerBoundConstraint(margin, 10 * margin)
        # The home orientation first (the units keep it); a faint pull toward
        # the home posture picks among the arm's configurations.
        ik.AddOrientationCost(world, self.R_home, self.tool, RotationMatrix(), 1.0)
        ik.prog().AddQuadraticErrorCost(1e-6 * np.eye(len(seed)), self.home, q)
        ik.prog().SetInitialGuess(q, seed)
        result = Solve(ik.prog())
        if not result.is_success():
            return None
        solution = result.GetSolution(q)
        X = tool_pose(plant, self.tool.name(), solution)
        if np.max(np.abs(X.translation() - p)) > 1.01 * POSITION_TOLERANCE:
            return None
        return solution

    def describe(self, cell: CellReach, q) -> None:
        plant = self.plant
        plant.SetPositions(self.context, q)
        X = self.tool.CalcPoseInWorld(self.context)
        cell.tilt_deg = float(np.degrees(np.arccos(np.clip(
            X.rotation().matrix()[:, 2] @ self.axis_home, -1, 1))))
        margins = np.minimum(q - self.lower, self.upper - q)
        k = int(np.argmin(margins))
        cell.joint_margin_deg, cell.tightest_joint = float(np.degrees(margins[k])), self.names[k]
        world = plant.world_frame()
        J = plant.CalcJacobianSpatialVelocity(self.context, JacobianWrtVariable.kV, self.tool,
                                              np.zeros(3), world, world)
        cell.min_singular_value = float(np.linalg.svd(J, compute_uv=False)[-1])


def check_reach(scenario: Scenario, arm: ArmConfig, criteria: Criteria,
                stride: int = 2) -> ReachResult:
    start = time.perf_counter()
    solver = _Solver(scenario, arm)
    embodiment = arm.embodiment
    low, high = reachable_box(embodiment)
    axes = lattice_axes(low, high, embodiment.fine_step, stride)
    shape = [len(a) for a in axes]
    cells: dict[tuple, CellReach] = {}
    solutions: dict[tuple, np.ndarray] = {}
    for index in itertools.product(*(range(n) for n in shape)):
        p = np.array([axes[d][index[d]] for d in range(3)])
        cell = CellReach(list(index), p.tolist(), reached=False)
        # Seeds: home, then the solutions of already solved neighbours (the
        # optimizer is local; a neighbour's posture is usually close).
        seeds = [solver.home] + [solutions[n] for n in _neighbours(index) if n in solutions]
        q = solver.reach(p, seeds)
        if isinstance(q, str):
            cell.reason = q
        else:
            cell.reached = True
            solutions[index] = q
            solver.describe(cell, q)
        cells[index] = cell
    result = ReachResult(arm.name, low.tolist(), high.tolist(), embodiment.fine_step, stride,
                         embodiment.max_tilt_deg, shape, list(cells.values()), None,
                         dataclasses.asdict(criteria), time.perf_counter() - start)
    usable = np.zeros(shape, bool)
    for index, cell in cells.items():
        usable[index] = result.usable(cell)
    result.suggested_box = _largest_clean_box(usable, axes)
    return result


def _neighbours(index):
    for d in range(3):
        for delta in (-1, 1):
            n = list(index)
            n[d] += delta
            yield tuple(n)


def _largest_clean_box(usable: np.ndarray, axes) -> dict | None:
    """The axis-aligned sub-box of the lattice with every cell usable and the
    most cells (exhaustive over the bounds: lattices here are small)."""
    if usable.all():
        return {"min": [float(a[0]) for a in axes], "max": [float(a[-1]) for a in axes],
                "cells": int(usable.size)}
    # Per z layer, 2D prefix sums of the unusable cells: any (x, y) rectangle's
    # count on every layer at once; the longest clean run of layers over it.
    bad = np.pad((~usable).astype(int), ((1, 0), (1, 0), (0, 0))).cumsum(0).cumsum(1)
    best, best_count = None, 0
    nx, ny, nz = usable.shape
    for x0, x1 in itertools.combinations_with_replacement(range(nx), 2):
        for y0, y1 in itertools.combinations_with_replacement(range(ny), 2):
            area = (x1 - x0 + 1) * (y1 - y0 + 1)
            if area * nz <= best_count:
                continue
            clean = (bad[x1 + 1, y1 + 1] - bad[x0, y1 + 1] - bad[x1 + 1, y0] + bad[x0, y0]) == 0
            z0, run = _longest_run(clean)
            if area * run > best_count:
                best, best_count = (x0, x1, y0, y1, z0, z0 + run - 1), area * run
    if best is None:
        return None
    x0, x1, y0, y1, z0, z1 = best
    return {"min": [float(axes[0][x0]), float(axes[1][y0]), float(axes[2][z0])],
            "max": [float(axes[0][x1]), float(axes[1][y1]), float(axes[2][z1])],
            "cells": int(best_count)}


def _longest_run(flags: np.ndarray) -> tuple[int, int]:
    """(start, length) of the longest run of True."""
    best_start, best, start = 0, 0, None
    for i, flag in enumerate(list(flags) + [False]):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            if i - start > best:
                best_start, best = start, i - start
            start = None
    return best_start, best
