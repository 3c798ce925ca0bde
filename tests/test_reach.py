"""The reachability check (station/reach.py) on the AgileX Piper's control plant."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from showharness_drake.station.arm_models import control_plant_at_origin
from showharness_drake.station.reach import ReachabilityCheck

# Tool straight down with the fingers closing along world y (j6 near 0).
R_DOWN = RotationMatrix.MakeYRotation(np.pi)
SEED = np.radians([0.0, 95.0, -64.0, 0.0, 64.0, 0.0])


@pytest.fixture(scope="module")
def control_plant():
    """The arm alone with the fingers welded, as the station's control plant."""
    return control_plant_at_origin(
        "package://showharness_models/agilex/piper.sdf", "piper_link0",
        [f"piper_joint{i}" for i in range(1, 7)], ["piper_finger_joint1", "piper_finger_joint2"])


@pytest.fixture(scope="module")
def check(control_plant):
    return ReachabilityCheck(control_plant, "piper_tcp")


def tcp_pose(plant, q):
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    return plant.GetFrameByName("piper_tcp").CalcPoseInWorld(ctx)


def test_a_reachable_target_passes_with_a_solution_inside_the_limits(control_plant, check):
    X_target = RigidTransform(R_DOWN, [0.32, 0.06, 0.08])
    ok, q, reason = check.check(X_target, SEED)
    assert ok and reason == ""
    X = tcp_pose(control_plant, q)
    assert np.max(np.abs(X.translation() - X_target.translation())) <= 1.01e-3
    angle = (X.rotation().inverse() @ X_target.rotation()).ToAngleAxis().angle()
    assert np.degrees(abs(angle)) <= 1.01
    margin = np.radians(2.0) - 1e-9
    assert np.all(q >= control_plant.GetPositionLowerLimits() + margin)
    assert np.all(q <= control_plant.GetPositionUpperLimits() - margin)


def test_the_solution_stays_near_the_seed(control_plant, check):
    # A small move from the seed's pose keeps the seed's configuration.
    X_seed = tcp_pose(control_plant, SEED)
    X_target = RigidTransform(X_seed.rotation(), X_seed.translation() + [0.0, 0.0, 0.02])
    ok, q, _ = check.check(X_target, SEED)
    assert ok
    assert np.max(np.abs(q - SEED)) < np.radians(10)


def test_a_target_a_metre_away_is_out_of_reach(check):
    ok, q, reason = check.check(RigidTransform(R_DOWN, [1.3, 0.0, 0.1]), SEED)
    assert not ok and q is None
    assert reason.startswith("out of reach")


def test_a_target_past_a_joint_limit_names_the_joint(check):
    # The same point, the tool turned 170 deg about the vertical: joint 6
    # would have to pass its 120 deg limit.
    X_target = RigidTransform(RotationMatrix.MakeZRotation(np.radians(170)) @ R_DOWN,
                              [0.32, 0.0, 0.08])
    assert check.check(RigidTransform(R_DOWN, [0.32, 0.0, 0.08]), SEED).ok
    ok, q, reason = check.check(X_target, SEED)
    assert not ok and q is None
    assert reason.startswith("joint limit") and "piper_joint6" in reason


def test_bad_seed_is_a_clear_error(check):
    with pytest.raises(ValueError, match="q_seed"):
        check.check(RigidTransform(R_DOWN, [0.32, 0.0, 0.08]), np.zeros(7))


def test_solution_agrees_with_check(check):
    reachable = RigidTransform(R_DOWN, [0.32, 0.06, 0.08])
    assert np.allclose(check.solution(reachable, SEED), check.check(reachable, SEED).q)
    assert check.solution(RigidTransform(R_DOWN, [1.3, 0.0, 0.1]), SEED) is None


@pytest.fixture(scope="module")
def collision_check(control_plant):
    from showharness_drake.station.self_collision import arm_collision_model
    model = arm_collision_model("package://showharness_models/agilex/piper.sdf", "piper_link0",
                                tuple(np.eye(4).ravel()),
                                ("piper_finger_joint1", "piper_finger_joint2"))
    return ReachabilityCheck(control_plant, "piper_tcp", collision_model=model), model


def test_a_pose_reachable_only_through_the_arm_itself_is_blocked_with_the_bodies(
        check, collision_check):
    safe, model = collision_check
    # Low and close in front of the base: the gripper would have to sink
    # into the base's column.
    X = RigidTransform(R_DOWN, [0.08, 0.06, -0.10])
    plain = check.check(X, SEED)
    assert plain.ok, "the kinematics alone reach it"
    context = model.diagram.CreateDefaultContext()
    assert model.closest_pair(context, plain.q, model.margin) is not None
    blocked = safe.check(X, SEED)
    assert not blocked.ok and blocked.q is None
    assert blocked.reason.startswith("self-collision: ")
    assert "piper_hand" in blocked.reason and "piper_link0" in blocked.reason
    assert safe.solution(X, SEED) is None


def test_the_folded_rest_pose_is_clear_of_self_collision(collision_check):
    """q = 0 is the SDK's zero, the folded rest pose the real arm sits in:
    the model's primitives must not call it a collision (the upper arm is
    bent around the folded forearm)."""
    _, model = collision_check
    context = model.diagram.CreateDefaultContext()
    assert model.closest_pair(context, np.zeros(6), model.margin) is None
    # ... and the check is not blind: folded further, the hand meets the base.
    assert model.closest_pair(context, np.radians([0, 100, -5, 0, 60, 0]), 0.0) is not None


def test_a_clear_pose_passes_the_self_collision_check_with_a_clear_solution(collision_check):
    safe, model = collision_check
    context = model.diagram.CreateDefaultContext()
    for p in ([0.25, 0.10, -0.09], [0.14, 0.0, 0.04], [0.35, -0.2, -0.08]):
        reach = safe.check(RigidTransform(R_DOWN, p), SEED)
        assert reach.ok, (p, reach.reason)
        assert model.closest_pair(context, reach.q, 0.9 * model.margin) is None
