import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.tasks import TASKS, get_task
from showharness_drake.tasks.catalogue import OBJECTS, RECEPTACLES
from showharness_drake.tasks.scene import scenario_for_task
from showharness_drake.tasks.spec import UnknownTaskError, WorldState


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


@pytest.mark.parametrize("name", sorted(TASKS))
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
