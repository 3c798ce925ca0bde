"""Declarative task specs and their physical success predicates.

A task names the models it needs, how to place them (a seeded sampler), the
instruction a policy is given, a success predicate over simulator ground
truth, a step cap, and the pick-and-place goal an oracle can play, or for
multi-object tasks a plan that names the next goal from the scene.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.tasks.catalogue import OBJECTS, RECEPTACLES, ObjectInfo, ReceptacleInfo


@dataclasses.dataclass(frozen=True)
class PickPlaceGoal:
    """What a scripted expert needs to know about one pick-and-place: which
    object, where it goes (a spot on a receptacle, or on the table), and what
    else stands on the table that the hand and the load must clear."""

    object_body: str            # model-scoped body name, e.g. 'block::block'
    target_body: str | None     # None: a spot on the table
    grasp_point: tuple[float, float, float]  # where the finger pads close, object frame (m)
    object_centre: tuple[float, float, float]  # object frame (m)
    object_half_height: float   # centre to bottom (and top) resting upright (m)
    target_surface: float       # height of the receptacle's support surface above its frame
    target_rim: float           # rim height above the support surface
    grasp_axis: str = "x"       # object axis the fingers close along
    grasp_symmetry_deg: float = 90.0  # yaw symmetry of that grasp (0: round, any yaw)
    # The spot: (x, y) in the target body's frame, or in the world when
    # target_body is None.
    target_offset: tuple[float, float] = (0.0, 0.0)
    # Put the *held object* (not the hand) over the spot: for insertion,
    # where the object sits between the fingers matters.
    align_held_object: bool = False
    # (body, height of its top above its frame origin): sideways moves keep
    # the fingertips, and any load, above these.
    obstacles: tuple[tuple[str, float], ...] = ()
    # None: let go with the held object's bottom about 1 cm above the support
    # surface. Given: set it down, letting go at the first lattice height
    # below this clearance (the hand presses a few mm): a peg must not drop.
    place_clearance: float | None = None

    def spot(self, poses: dict[str, RigidTransform]) -> np.ndarray:
        """Where the object goes: world (x, y) and the support surface's height."""
        x, y = self.target_offset
        if self.target_body is None:
            return np.array([x, y, self.target_surface])
        X = poses[self.target_body]
        p = X @ np.array([x, y, 0.0])
        return np.array([p[0], p[1], X.translation()[2] + self.target_surface])


# (poses of every body, goals already played) -> the next goal, or None when done
GoalPlan = Callable[[dict[str, RigidTransform], tuple[PickPlaceGoal, ...]], "PickPlaceGoal | None"]


@dataclasses.dataclass(frozen=True)
class HandState:
    tcp: RigidTransform
    gripper_width: float
    gripper_open_width: float


@dataclasses.dataclass(frozen=True)
class WorldState:
    """What a success predicate may look at (all ground truth). `tcp` and the
    gripper fields are the first arm's; `hands` has every arm's."""

    poses: dict[str, RigidTransform]              # model-scoped body name -> pose
    speeds: dict[str, float]                      # body name -> linear speed (m/s)
    tcp: RigidTransform
    gripper_width: float
    gripper_open_width: float
    # Bodies in the order they were first put away (tasks with `arrivals`).
    arrivals: tuple[str, ...] = ()
    hands: dict[str, HandState] = dataclasses.field(default_factory=dict)


MAX_PLACEMENT_TRIES = 10_000  # rejection sampling gives up with a clear error after this


@dataclasses.dataclass(frozen=True)
class PlacementRegion:
    """Where objects go: the rectangle lo..hi (x, y), or the ring of it between
    `inner` and `outer`, as fractions of its half-extent about its centre."""

    lo: np.ndarray
    hi: np.ndarray
    inner: float = 0.0
    outer: float = 1.0

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        centre, half = (self.lo + self.hi) / 2, (self.hi - self.lo) / 2
        for _ in range(MAX_PLACEMENT_TRIES):
            u = rng.uniform(-self.outer, self.outer, 2)
            if np.max(np.abs(u)) >= self.inner:
                return centre + u * half
        raise ValueError(f"placement region {self} has (almost) no area to sample from")


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    name: str
    instruction: str
    models: dict[str, str]            # model instance name -> model file the task needs
    bodies: tuple[str, ...]           # bodies the success predicate reads
    # (rng, region or None for the task's own) -> body name -> pose
    sample_placement: Callable[[np.random.Generator, "PlacementRegion | None"],
                               dict[str, RigidTransform]]
    success: Callable[[WorldState], bool]
    goal: PickPlaceGoal | None = None
    max_steps: int | None = None      # None: the scenario's decision.max_steps (50)
    held_out: bool = False            # never shown in fine-tuning demonstrations
    # Embodiment fields the task sets, e.g. a 1 cm step for fine-grained work.
    embodiment_overrides: dict = dataclasses.field(default_factory=dict)
    # Several pick-and-places: what to do next given the scene (replaces `goal`).
    plan: GoalPlan | None = None
    # For order-sensitive tasks: the bodies put away in this state; the
    # success monitor records the order they first appear in.
    arrivals: Callable[[WorldState], set[str]] | None = None
    # The object has to be turned to: a VLM is offered ROTATE units.
    needs_rotation: bool = False
    # Laid out by its own rule: no workspace-shift conditions.
    fixed_layout: bool = False
    # Two-arm tasks: each arm's own plan (arm name -> plan), and which arm
    # must have finished before another starts (a handover: the giver first).
    arm_plans: dict[str, GoalPlan] | None = None
    arm_waits_for: dict[str, str] = dataclasses.field(default_factory=dict)
    # Seconds the scene gets after DONE before success is judged, at least
    # (None: the scenario's decision.done_settle_time).
    done_settle_time: float | None = None

    def step_cap(self, scenario_cap: int) -> int:
        return self.max_steps if self.max_steps is not None else scenario_cap

    def settle_time(self, scenario_settle: float) -> float:
        return max(self.done_settle_time or 0.0, scenario_settle)

    @property
    def playable(self) -> bool:
        """A scripted expert can play it."""
        return self.goal is not None or self.plan is not None or self.arm_plans is not None

    @property
    def arms(self) -> tuple[str, ...] | None:
        """The arms a two-arm task is written for (None: any one arm)."""
        return tuple(self.arm_plans) if self.arm_plans is not None else None

    def next_goal(self, poses: dict[str, RigidTransform],
                  done: tuple[PickPlaceGoal, ...]) -> PickPlaceGoal | None:
        if self.plan is not None:
            return self.plan(poses, done)
        return None if done or self.goal is None else self.goal


# -- predicates -------------------------------------------------------------------------
def resting_in(state: WorldState, obj: ObjectInfo, receptacle: ReceptacleInfo,
               max_speed: float = 0.03) -> bool:
    """`obj` lies on `receptacle`'s support surface, inside its usable radius,
    and has come to rest (not held above it, not on the rim, not outside)."""
    centre = state.poses[obj.body] @ np.asarray(obj.centre, dtype=float)
    X_rec = state.poses[receptacle.body]
    if receptacle.half_extent is not None:
        d = X_rec.inverse() @ centre
        inside = abs(d[0]) <= receptacle.half_extent[0] and abs(d[1]) <= receptacle.half_extent[1]
    else:
        d = centre - X_rec.translation()
        inside = float(np.hypot(d[0], d[1])) <= receptacle.radius
    height = d[2] - receptacle.surface      # centre above the support surface
    # Upright the centre is half_height up; tipped over it may sit higher or lower.
    h = obj.half_height
    lying = 0.4 * h - 0.006 <= height <= 2.0 * h + 0.01
    return inside and lying and state.speeds[obj.body] <= max_speed


def gripper_released_and_clear(state: WorldState, obj: ObjectInfo, *, clearance: float = 0.015,
                               open_fraction: float = 0.85) -> bool:
    """Fingers open and the tool centre above the object's top, or away from it."""
    if state.gripper_width < open_fraction * state.gripper_open_width:
        return False
    p_tcp = state.tcp.translation()
    p_obj = state.poses[obj.body] @ np.asarray(obj.centre, dtype=float)
    above = p_tcp[2] - (p_obj[2] + obj.half_height) >= clearance
    away = float(np.hypot(*(p_tcp[:2] - p_obj[:2]))) >= 0.08
    return above or away


# -- object-to-receptacle tasks -----------------------------------------------------------
PLACEMENT_REGION = PlacementRegion(np.array([0.40, -0.22]), np.array([0.65, 0.22]))


def goal_for(obj: ObjectInfo, target: ReceptacleInfo | None, *, spot=(0.0, 0.0),
             align_held_object: bool = False, obstacles=(),
             place_clearance: float | None = None) -> PickPlaceGoal:
    """Put `obj` at `spot` on `target` (or on the table, spot in the world);
    `obstacles` are the other objects and receptacles standing around."""
    return PickPlaceGoal(
        object_body=obj.body, target_body=target.body if target else None,
        grasp_point=obj.grasp_point, object_centre=obj.centre,
        object_half_height=obj.half_height,
        target_surface=target.surface if target else 0.0, target_rim=target.rim if target else 0.0,
        grasp_axis=obj.grasp_axis, grasp_symmetry_deg=obj.grasp_symmetry_deg,
        target_offset=tuple(map(float, spot)), align_held_object=align_held_object,
        obstacles=tuple((o.body, o.top) for o in obstacles), place_clearance=place_clearance)


def resting_pose(obj: ObjectInfo, xy, yaw: float = 0.0, support: float = 0.0) -> RigidTransform:
    """`obj` standing upright on a surface at height `support`, centred on xy."""
    return RigidTransform(RollPitchYaw(0, 0, yaw),
                          [xy[0], xy[1], support + obj.half_height - obj.centre[2] + 1e-4])


# A ball let go just above a plate still rolls on its flat at 3-4 cm/s a
# second later (over the 3 cm/s "at rest" bound), then stops on it: measured
# on the Piper's tennis_ball_to_plate trials 1 and 6 of cross_embodiment,
# both resting on the plate at 3 s. Objects that roll are judged after this.
ROLLING_SETTLE_TIME = 3.0   # s


def pick_place_task(obj_name: str, receptacle_name: str, held_out: bool = False, *,
                    name: str | None = None, instruction: str | None = None,
                    yaw_deg: float | None = None, embodiment_overrides: dict | None = None,
                    max_steps: int | None = None, align_held_object: bool = False,
                    place_clearance: float | None = None,
                    success: Callable[[WorldState], bool] | None = None,
                    needs_rotation: bool = False) -> TaskSpec:
    """Put `obj_name` on or in `receptacle_name`. `yaw_deg` fixes the object's
    yaw (else it is drawn in +-45 deg); `embodiment_overrides` e.g. sets the
    step sizes the task is played with; `success` replaces "resting on the
    receptacle, gripper released and clear"."""
    obj, rec = OBJECTS[obj_name], RECEPTACLES[receptacle_name]
    gap = obj.footprint + rec.footprint + 0.03

    def placement(rng: np.random.Generator, region: PlacementRegion | None = None):
        region = region or PLACEMENT_REGION
        for _ in range(MAX_PLACEMENT_TRIES):
            a, b = region.sample(rng), region.sample(rng)
            if np.linalg.norm(a - b) >= gap:
                break
        else:
            raise ValueError(f"cannot place {obj.name} and {rec.name} {gap:.2f} m apart in {region}")
        yaw = rng.uniform(-np.pi / 4, np.pi / 4) if yaw_deg is None else np.radians(yaw_deg)
        return {obj.body: resting_pose(obj, a, yaw),
                rec.body: RigidTransform([*b, rec.rest_height + 1e-4])}

    def resting_on_it(state: WorldState) -> bool:
        return resting_in(state, obj, rec) and gripper_released_and_clear(state, obj)

    return TaskSpec(
        name=name or f"{obj.name}_to_{rec.name}",
        instruction=instruction or (f"Pick up {obj.description} and put it "
                                    f"{'in' if rec.rim > 0.02 else 'on'} {rec.description}."),
        models={obj.name: obj.file, rec.name: rec.file},
        bodies=(obj.body, rec.body), sample_placement=placement,
        success=success or resting_on_it,
        goal=goal_for(obj, rec, align_held_object=align_held_object,
                      place_clearance=place_clearance),
        held_out=held_out, embodiment_overrides=dict(embodiment_overrides or {}),
        max_steps=max_steps, needs_rotation=needs_rotation,
        done_settle_time=ROLLING_SETTLE_TIME if obj.trait == "rolls" else None)


# The paper's cross-task set: five objects x {plate, bowl}; the teddy bear and
# the chess piece are held out of fine-tuning demonstrations.
CROSS_TASK_OBJECTS = ("block", "banana", "tennis_ball", "teddy_bear", "chess_piece")
HELD_OUT_OBJECTS = ("teddy_bear", "chess_piece")


# -- Sec. 5.3 capability scenarios ------------------------------------------------------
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


def _fixed_layout(task: str):
    """A check for scenes laid out by their own rule: they have no
    workspace-shift variant."""
    def check(region: PlacementRegion | None):
        if region is not None:
            raise ValueError(f"task {task!r} has a fixed layout: it has no workspace-shift variant")
    return check


def _scatter(rng, n: int, lo, hi, gap: float) -> list[np.ndarray]:
    """`n` points in the rectangle lo..hi, pairwise at least `gap` apart."""
    for _ in range(MAX_PLACEMENT_TRIES):
        points = [rng.uniform(lo, hi) for _ in range(n)]
        if all(np.linalg.norm(a - b) >= gap for i, a in enumerate(points) for b in points[i + 1:]):
            return points
    raise ValueError(f"cannot scatter {n} objects {gap} m apart in {lo}..{hi}")


def fixed_sequence(goals: tuple[PickPlaceGoal, ...]) -> GoalPlan:
    return lambda poses, done: goals[len(done)] if len(done) < len(goals) else None


# Hidden block: a 3 cm block under one of three upside-down cups in a row.
CUP_SPACING = 0.10
CUP_SET_ASIDE = 0.13        # a lifted cup is put down this far toward the robot
CUPS = tuple(OBJECTS["cup"].instance(f"cup_{side}", f"the {side} cup")
             for side in ("left", "middle", "right"))


def hidden_block_task() -> TaskSpec:
    block, plate = OBJECTS["small_block"], RECEPTACLES["plate"]
    check_region = _fixed_layout("hidden_block")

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
    check_region = _fixed_layout("spell_show")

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
    check_region = _fixed_layout("put_away_in_order")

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


def _registry() -> dict[str, TaskSpec]:
    tasks = {}
    for obj in CROSS_TASK_OBJECTS:
        for rec in ("plate", "bowl"):
            task = pick_place_task(obj, rec, held_out=obj in HELD_OUT_OBJECTS)
            tasks[task.name] = task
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
    from showharness_drake.tasks.dual import dual_arm_tasks  # needs this module's helpers
    tasks.update(dual_arm_tasks())
    return tasks


TASKS: dict[str, TaskSpec] = _registry()


class UnknownTaskError(KeyError):
    def __str__(self):
        return self.args[0]


def get_task(name: str) -> TaskSpec:
    try:
        return TASKS[name]
    except KeyError:
        raise UnknownTaskError(
            f"unknown task {name!r}; known tasks: {', '.join(sorted(TASKS))}") from None
