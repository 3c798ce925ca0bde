import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from showharness_drake.actions import parse_action
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.interpreter import ActionCommand, SemanticInterpreter, ground

DOWN = RollPitchYaw(np.pi, 0, 0)
AXIS = np.array([0.0, 0.0, -1.0])


@pytest.fixture
def spec():
    return EmbodimentSpec()


def start(x=0.5, y=0.0, z=0.3):
    return RigidTransform(DOWN, [x, y, z])


def test_move_maps_through_R_E(spec):
    X, r = ground(spec, start(), parse_action("MV_FWD"), 0.02, AXIS)
    np.testing.assert_allclose(X.translation(), [0.52, 0.0, 0.3])  # forward is +x
    assert r.status == "ok" and r.applied_translation == pytest.approx((0.02, 0, 0))
    diagonals = EmbodimentSpec(composite_moves=True)
    X, _ = ground(diagonals, start(), parse_action("MV_LEFT+MV_UP"), 0.04, AXIS)
    np.testing.assert_allclose(X.translation(), [0.5, -0.04, 0.34])


def test_composites_are_blocked_unless_the_embodiment_grounds_them(spec):
    assert not spec.composite_moves
    X, r = ground(spec, start(), parse_action("MV_FWD+MV_LEFT"), 0.02, AXIS)
    assert r.blocked and "composite_moves" in r.reason
    np.testing.assert_allclose(X.translation(), start().translation())


def test_floor_and_workspace_block_without_moving(spec):
    X0 = start(z=0.025)
    X, r = ground(spec, X0, parse_action("MV_DOWN"), 0.02, AXIS)
    assert r.blocked and "table floor" in r.reason
    np.testing.assert_allclose(X.translation(), X0.translation())
    assert r.commanded_translation[2] == pytest.approx(-0.02) and r.applied_translation == (0, 0, 0)
    _, r = ground(spec, start(x=0.79), parse_action("MV_FWD"), 0.04, AXIS)
    assert r.blocked and "x max" in r.reason
    # Moving back inside from outside the box is allowed.
    _, r = ground(spec, start(x=0.85), parse_action("MV_BACK"), 0.02, AXIS)
    assert r.status == "ok"


def test_per_step_limit_clips_and_says_so(spec):
    X, r = ground(spec, start(), parse_action("MV_UP"), 0.10, AXIS)
    assert r.clipped and "per-step" in r.reason
    np.testing.assert_allclose(X.translation()[2], 0.3 + spec.max_translation_per_step)


def test_rotation_is_fifteen_degrees_about_semantic_axis(spec):
    X0 = start()
    X, r = ground(spec, X0, parse_action("ROTATE_CCW"), 15.0, AXIS)
    angle = X0.rotation().InvertAndCompose(X.rotation()).ToAngleAxis()
    assert np.degrees(angle.angle()) == pytest.approx(15.0)
    np.testing.assert_allclose(X.translation(), X0.translation())
    assert r.applied_rotation_deg == pytest.approx(15.0)
    # Tilting the approach axis past the limit is blocked.
    X = X0
    for _ in range(5):
        X, r = ground(spec, X, parse_action("ROTATE_CW:x"), 15.0, AXIS)
    assert r.status == "ok"
    X, r = ground(spec, X, parse_action("ROTATE_CW:x"), 15.0, AXIS)
    assert r.blocked and "tilt" in r.reason


def test_gripper_and_done_leave_the_pose_alone(spec):
    for token, status in [("GRASP", "gripper"), ("RELEASE", "gripper"), ("DONE", "no_motion"),
                          ("STILL", "no_motion")]:
        X, r = ground(spec, start(), parse_action(token), 0.02, AXIS)
        assert r.status == status
        np.testing.assert_allclose(X.GetAsMatrix4(), start().GetAsMatrix4())


def test_interpreter_system_applies_each_command_once(spec):
    builder = DiagramBuilder()
    interp = builder.AddSystem(SemanticInterpreter(spec, "franka", update_period=0.01))
    cmd = builder.AddSystem(ConstantValueSource(AbstractValue.Make(
        ActionCommand(1, parse_action("MV_UP"), 0.02))))
    pose = builder.AddSystem(ConstantValueSource(AbstractValue.Make(start())))
    builder.Connect(cmd.get_output_port(), interp.GetInputPort("action"))
    builder.Connect(pose.get_output_port(), interp.GetInputPort("franka.ee_pose_measured"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(0.1)  # ten updates, one command
    ctx = interp.GetMyContextFromRoot(sim.get_context())
    X = interp.GetOutputPort("franka.ee_pose_command").Eval(ctx)
    np.testing.assert_allclose(X.translation(), [0.5, 0.0, 0.32])
    assert interp.GetOutputPort("franka.step_result").Eval(ctx).seq == 1
    assert interp.GetOutputPort("franka.gripper_command").Eval(ctx)[0] == spec.gripper_open_width


def _outside(spec, x):
    lo, hi = spec.workspace_bounds()
    return np.maximum(np.maximum(lo - x, x - hi), 0.0)


# (axis, side of the box the hand starts on, the one unit that brings it back).
OUTSIDE = [(0, "min", "MV_FWD"), (0, "max", "MV_BACK"), (1, "min", "MV_RIGHT"),
           (1, "max", "MV_LEFT"), (2, "min", "MV_UP"), (2, "max", "MV_DOWN")]
UNITS = ["MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP", "MV_DOWN", "ROTATE_CW", "ROTATE_CCW",
         "ROTATE_CW:x", "ROTATE_CCW:x", "ROTATE_CW:y", "ROTATE_CCW:y"]


@pytest.mark.parametrize("axis,side,back", OUTSIDE)
def test_a_hand_outside_the_box_is_only_brought_back(spec, axis, side, back):
    # An arm that starts 50 mm outside one face (below the table floor for z min).
    lo, hi = spec.workspace_bounds()
    x0 = (lo + hi) / 2
    x0[axis] = lo[axis] - 0.05 if side == "min" else hi[axis] + 0.05
    X0 = RigidTransform(DOWN, x0)
    admitted = []
    for token in UNITS:
        step = 15.0 if token.startswith("ROTATE") else 0.02
        X, r = ground(spec, X0, parse_action(token), step, AXIS)
        if r.status in ("ok", "clipped"):
            admitted.append(token)
            before, after = _outside(spec, x0), _outside(spec, X.translation())
            assert np.all(after <= before + 1e-12) and after.sum() < before.sum(), token
        else:
            assert r.blocked and X.IsExactlyEqualTo(X0), token
            what = "table floor" if (axis, side) == (2, "min") else f"workspace {'xyz'[axis]} {side}"
            assert f"{'xyz'[axis]} {x0[axis]:.3f} m is 50.0 mm" in r.reason and what in r.reason, r.reason
    assert admitted == [back]
    # Gripper units still work out there; once back inside, everything is as before.
    assert ground(spec, X0, parse_action("GRASP"), 0.02, AXIS)[1].status == "gripper"
    X = X0
    for _ in range(3):
        X, r = ground(spec, X, parse_action(back), 0.02, AXIS)
        assert r.status == "ok"
    assert not _outside(spec, X.translation()).any()
    assert ground(spec, X, parse_action("ROTATE_CW"), 15.0, AXIS)[1].status == "ok"


def test_a_diagonal_from_outside_must_not_go_further_out_on_any_axis():
    spec = EmbodimentSpec(composite_moves=True)
    X0 = start(x=0.15)                       # 50 mm short of x min
    _, r = ground(spec, X0, parse_action("MV_FWD+MV_LEFT"), 0.02, AXIS)
    assert r.status == "ok"                  # back on x, inside on y
    X1 = start(x=0.15, y=-0.39)
    _, r = ground(spec, X1, parse_action("MV_FWD+MV_LEFT"), 0.02, AXIS)
    assert r.blocked and "y -0.410 m below the workspace y min" in r.reason


@pytest.mark.parametrize("value", [0.0, -5.0, 400.0, float("nan")])
def test_a_joint_step_bound_out_of_range_names_the_field(value):
    from showharness_drake.config_errors import ConfigError
    with pytest.raises(ConfigError, match="embodiment.max_joint_step_deg"):
        EmbodimentSpec(max_joint_step_deg=value)
