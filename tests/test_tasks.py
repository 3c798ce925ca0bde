import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.tasks import TASKS, get_task
from showharness_drake.tasks.capability import (
    CUP_SET_ASIDE, CUPS, LETTER_SLOTS, LETTERS, PUT_AWAY_ORDER)
from showharness_drake.tasks.catalogue import OBJECTS, RECEPTACLES
from showharness_drake.tasks.layout import resting_pose
from showharness_drake.tasks.registry import UnknownTaskError
from showharness_drake.tasks.scene import scenario_for_task
from showharness_drake.tasks.task_types import WorldState


def state(task, obj_xyz, rec_xyz=None, tcp_z=0.12, width=0.08, speed=0.0, tcp_xy=None,
          obj_rpy=(0, 0, 0)):
    obj_body, rec_body = task.bodies
    rec_xyz = rec_pose(task) if rec_xyz is None else rec_xyz
    tcp_xy = obj_xyz[:2] if tcp_xy is None else tcp_xy
    return WorldState(
        poses={obj_body: RigidTransform(RollPitchYaw(*obj_rpy), obj_xyz),
               rec_body: RigidTransform(rec_xyz)},
        speeds={obj_body: speed, rec_body: 0.0},
        tcp=RigidTransform([*tcp_xy, tcp_z]), gripper_width=width, gripper_open_width=0.08)


def rec_pose(task):
    return (0.5, 0.1, RECEPTACLES[task.bodies[1].split("::")[0]].rest_height)


# One object onto one receptacle (the mug is judged in the hand: test_tasks_handle.py).
SINGLE_PICK_PLACE = sorted(n for n, t in TASKS.items() if t.goal is not None
                           and t.goal.hold_lift is None and len(t.bodies) == 2)


@pytest.mark.parametrize("name", SINGLE_PICK_PLACE)
def test_success_predicate_passes_and_fails_physically(name):
    task = get_task(name)
    obj = OBJECTS[task.bodies[0].split("::")[0]]
    rec = RECEPTACLES[task.bodies[1].split("::")[0]]
    # Object frame heights that put its centre where we want it.
    frame_z = lambda centre_z: centre_z - obj.centre[2]
    on_z = rec.surface + obj.half_height
    on_z += rec.rest_height
    on = (0.5, 0.1, frame_z(on_z))
    top = on_z + obj.half_height
    assert task.success(state(task, on, tcp_z=top + 0.03))
    beside = (0.5 + rec.radius + 0.04, 0.1, frame_z(obj.half_height))
    assert not task.success(state(task, beside, tcp_z=top + 0.03))
    above = (0.5, 0.1, frame_z(on_z + 2 * obj.half_height + 0.03))
    assert not task.success(state(task, above, tcp_z=top + 0.2))                      # held above
    assert not task.success(state(task, on, tcp_z=top + 0.03, width=0.03))            # still closed
    assert not task.success(state(task, on, tcp_z=top + 0.03, speed=0.2))             # still moving
    assert not task.success(state(task, on, tcp_z=top))                               # not clear


def test_placements_are_seeded_and_apart():
    task = get_task("block_to_plate")
    a = task.sample_placement(np.random.default_rng(7))
    b = task.sample_placement(np.random.default_rng(7))
    c = task.sample_placement(np.random.default_rng(8))
    assert all(np.allclose(a[k].GetAsMatrix4(), b[k].GetAsMatrix4()) for k in a)
    assert not np.allclose(a["block::block"].translation(), c["block::block"].translation())
    for seed in range(50):
        p = task.sample_placement(np.random.default_rng(seed))
        d = p["block::block"].translation()[:2] - p["plate::plate"].translation()[:2]
        assert np.linalg.norm(d) > 0.12


def test_fine_grained_tasks_set_a_one_centimetre_step(scenario):
    fitted = scenario_for_task(scenario, get_task("block_stacking"))
    assert (fitted.embodiment.fine_step, fitted.embodiment.coarse_step) == (0.01, 0.02)
    assert scenario.embodiment.fine_step == 0.02  # the scenario itself is untouched
    yaws = {round(np.degrees(get_task(f"carrot_grasp_{a}").sample_placement(
        np.random.default_rng(0))["carrot::carrot"].rotation().ToRollPitchYaw().yaw_angle()))
        for a in (0, 45, 90)}
    assert yaws == {0, 45, 90}


def test_scene_keeps_robot_and_table_and_only_the_task_objects(scenario):
    names = lambda sc: [d.add_model.name for d in sc.directives if d.add_model]
    assert names(scenario_for_task(scenario, get_task("block_to_plate"))) == \
        ["table", "panda", "block", "plate"]
    with pytest.raises(UnknownTaskError, match="known tasks"):
        get_task("juggle")


def world(poses: dict, tcp_xyz=(0.3, 0.0, 0.3), width=0.08, speeds=None, arrivals=()):
    return WorldState(poses=poses, speeds=speeds or {k: 0.0 for k in poses},
                      tcp=RigidTransform(list(tcp_xyz)), gripper_width=width,
                      gripper_open_width=0.08, arrivals=arrivals)


def test_peg_counts_only_when_inserted_deep_and_upright():
    task = get_task("peg_insertion")
    peg, base = "peg::peg", "peg_base::peg_base"
    X_base = RigidTransform(RollPitchYaw(0, 0, 0.4), [0.5, 0.1, 0.0])
    in_hole = lambda xy=(0, 0), z=0.01, rpy=(0, 0, 0): X_base @ RigidTransform(RollPitchYaw(*rpy),
                                                                           [*xy, z])
    ok = lambda X, **kw: task.success(world({peg: X, base: X_base}, **kw))
    assert ok(in_hole())
    assert ok(in_hole(xy=(0.007, -0.007)))                        # within the play
    assert not ok(in_hole(z=0.04))                                # standing on the top face
    assert not ok(in_hole(z=0.025))                               # only 1.5 cm in
    assert not ok(in_hole(xy=(0.03, 0.0), z=0.04))                # beside the hole
    assert ok(in_hole(rpy=(0.35, 0, 0)))                          # seated, leaning on the rim
    assert not ok(in_hole(rpy=(0.7, 0, 0)))                       # tipped further than the hole allows
    assert not ok(in_hole(), width=0.02)                          # still held
    assert not ok(in_hole(), tcp_xyz=(*X_base.translation()[:2], 0.07))  # fingers around it


def hidden_scene(seed):
    return get_task("hidden_block").sample_placement(np.random.default_rng(seed))


def play_plan(task, poses):
    """The task's plan played out by moving each goal's object onto its spot."""
    poses, done = dict(poses), ()
    while (g := task.next_goal(poses, done)) is not None and len(done) < 20:
        spot = g.spot(poses)
        X = poses[g.object_body]
        poses[g.object_body] = RigidTransform(X.rotation(), [spot[0], spot[1], X.translation()[2]])
        done += (g,)
    return poses, done


def test_hidden_block_layout_and_search_order():
    hidden_under = set()
    for seed in range(30):
        poses = hidden_scene(seed)
        block = poses["small_block::small_block"].translation()
        ys = [poses[c.body].translation()[1] for c in CUPS]
        assert ys == sorted(ys)                                   # left, middle, right in the image
        under = [i for i, c in enumerate(CUPS)
                 if np.linalg.norm(poses[c.body].translation()[:2] - block[:2]) < 1e-6]
        assert len(under) == 1
        hidden_under.add(under[0])
        _, done = play_plan(get_task("hidden_block"), poses)
        lifted = [g.object_body for g in done[:-1]]
        # Cups are lifted left to right until the block shows, then it goes to the plate.
        assert lifted == [c.body for c in CUPS[:under[0] + 1]]
        assert done[-1].object_body == "small_block::small_block"
        assert done[-1].target_body == "plate::plate"
        assert all(np.isclose(g.spot(poses)[0], poses[g.object_body].translation()[0] - CUP_SET_ASIDE)
                   for g in done[:-1])
    assert hidden_under == {0, 1, 2}


def test_hidden_block_succeeds_only_on_the_plate():
    task = get_task("hidden_block")
    poses = hidden_scene(3)
    plate = poses["plate::plate"].translation()
    block = "small_block::small_block"
    assert not task.success(world(poses))                          # still under its cup
    on_plate = {**poses, block: RigidTransform([plate[0], plate[1], 0.012])}
    assert task.success(world(on_plate))
    assert not task.success(world(on_plate, width=0.02, tcp_xyz=(plate[0], plate[1], 0.04)))
    with pytest.raises(ValueError, match="fixed layout"):
        task.sample_placement(np.random.default_rng(0), object())


def letters_at(xs, ys, yaws=(0, 0, 0, 0), zs=(0, 0, 0, 0)):
    return {o.body: RigidTransform(RollPitchYaw(0, 0, yaw), [x, y, z])
            for o, x, y, yaw, z in zip(LETTERS, xs, ys, yaws, zs)}


def test_show_predicate_reads_the_row_left_to_right():
    task = get_task("spell_show")
    ys = [s[1] for s in LETTER_SLOTS]
    row = [0.44] * 4
    assert task.success(world(letters_at(row, ys)))
    assert task.success(world(letters_at([0.44, 0.45, 0.43, 0.44], ys, yaws=(0.3, -0.5, 0.1, 0))))
    assert not task.success(world(letters_at(row, [ys[1], ys[0], ys[2], ys[3]])))   # HSOW
    assert not task.success(world(letters_at(row, ys[::-1])))                          # WOHS
    assert not task.success(world(letters_at(row, ys, yaws=(0, np.pi, 0, 0))))         # H upside down
    assert not task.success(world(letters_at([0.44, 0.52, 0.44, 0.44], ys)))           # not a row
    assert not task.success(world(letters_at(row, [-0.06, -0.03, 0.0, 0.03])))        # on top of each other
    assert not task.success(world(letters_at(row, ys, zs=(0, 0.05, 0, 0))))            # one still lifted


def test_show_scatter_never_starts_spelled_and_the_plan_spells_it():
    task = get_task("spell_show")
    for seed in range(30):
        poses = task.sample_placement(np.random.default_rng(seed))
        p = np.array([poses[o.body].translation() for o in LETTERS])
        assert list(np.argsort(p[:, 1])) != [0, 1, 2, 3]
        assert min(np.linalg.norm(a[:2] - b[:2]) for i, a in enumerate(p) for b in p[i + 1:]) >= 0.085
        assert not task.success(world(poses))
        final, done = play_plan(task, poses)
        assert [g.object_body for g in done] == [o.body for o in LETTERS]
        assert task.success(world(final))


def test_put_away_needs_the_demonstrated_order():
    task = get_task("put_away_in_order")
    poses = task.sample_placement(np.random.default_rng(0))
    final, done = play_plan(task, poses)
    order = tuple(f"{n}::{n}" for n in PUT_AWAY_ORDER)
    assert tuple(g.object_body for g in done) == order
    assert all(g.target_body == "tray::tray" for g in done)
    # Resting in the tray: lift each object onto the tray's floor.
    tray = final["tray::tray"].translation()
    for n in PUT_AWAY_ORDER:
        obj = OBJECTS[n]
        xy = final[f"{n}::{n}"].translation()[:2]
        assert abs(xy[1] - tray[1]) < 1e-6 and abs(xy[0] - tray[0]) <= 0.09 + 1e-6
        final[f"{n}::{n}"] = resting_pose(obj, xy, support=0.014)
    assert task.success(world(final, arrivals=order))
    assert not task.success(world(final, arrivals=order[::-1]))
    assert not task.success(world(final, arrivals=order[:2]))
    assert not task.success(world(poses, arrivals=order))        # nothing in the tray
    beside = {**final, order[2]: resting_pose(OBJECTS[PUT_AWAY_ORDER[2]], tray[:2] + [0.0, 0.1])}
    assert not task.success(world(beside, arrivals=order))       # over the tray's side wall
    assert task.arrivals(world(final)) == set(order)
    assert task.arrivals(world(poses)) == set()


@pytest.mark.parametrize("order_played,succeeds", [((0, 1, 2), True), ((1, 0, 2), False)])
def test_monitor_records_the_order_objects_are_put_away(order_played, succeeds):
    from pydrake.multibody.math import SpatialVelocity
    from pydrake.systems.analysis import Simulator

    from showharness_drake.tasks.monitor import TaskSuccessMonitor
    task = get_task("put_away_in_order")
    names = list(task.bodies)
    monitor = TaskSuccessMonitor(task, {"franka": 0.08}, {n: i for i, n in enumerate(names)})
    simulator = Simulator(monitor)
    context = simulator.get_mutable_context()
    poses = task.sample_placement(np.random.default_rng(1))
    tray = poses["tray::tray"].translation()
    monitor.GetInputPort("body_spatial_velocities").FixValue(
        context, [SpatialVelocity.Zero()] * len(names))
    monitor.GetInputPort("franka.ee_pose_measured").FixValue(context, RigidTransform([0.3, 0, 0.3]))
    monitor.GetInputPort("franka.gripper_width_measured").FixValue(context, [0.08])
    show = lambda: monitor.GetInputPort("body_poses").FixValue(context, [poses[n] for n in names])
    show()
    simulator.Initialize()
    played = [PUT_AWAY_ORDER[i] for i in order_played]
    for k, n in enumerate(played):
        spot = tray[:2] + [0.09 * (k - 1), 0.0]
        poses[f"{n}::{n}"] = resting_pose(OBJECTS[n], spot, support=0.014)
        show()
        simulator.AdvanceTo(context.get_time() + 0.35)
    assert monitor.world_state(context).arrivals == tuple(f"{n}::{n}" for n in played)
    assert monitor.GetOutputPort("task_success").Eval(context)[0] == (1.0 if succeeds else 0.0)
