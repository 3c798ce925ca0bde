import numpy as np
import pytest
from hypothesis import given, strategies as st

from showharness_drake.actions import (
    Action, ActionParseError, MOVE_DIRECTIONS, Unit, parse_action, vocabulary)


@pytest.mark.parametrize("token", vocabulary())
def test_every_vocabulary_token_round_trips(token):
    action = parse_action(token)
    assert parse_action(action.token) == action


def test_parse_forgives_case_and_space_but_not_words():
    assert parse_action("  mv_fwd ") == Action((Unit.MV_FWD,))
    assert parse_action("rotate_ccw(x)").axis == "x"
    assert parse_action("ROTATE_CW").axis == "z"
    for bad in ["MOVE_FORWARD", "MV_FWD MV_LEFT", "", "GRASP+RELEASE", "ROTATE_CW:q", "MV_FWD+MV_BACK",
                "MV_UP+MV_UP", "MV_FWD+MV_LEFT+MV_UP", "DONE:x"]:
        with pytest.raises(ActionParseError):
            parse_action(bad)


def test_unknown_token_error_lists_vocabulary():
    with pytest.raises(ActionParseError, match="MV_FWD.*GRASP"):
        parse_action("JUMP")


def test_composite_moves_both_axes_one_step():
    a = parse_action("MV_FWD+MV_LEFT")
    assert a.is_composite and a.kind == "move"
    np.testing.assert_array_equal(a.translation_direction(), [1, 1, 0])
    assert parse_action("MV_LEFT+MV_FWD").token == "MV_LEFT+MV_FWD"


def test_rotation_vectors_follow_clockwise_convention():
    np.testing.assert_array_equal(parse_action("ROTATE_CW").rotation_vector(), [0, 0, -1])
    np.testing.assert_array_equal(parse_action("ROTATE_CCW:y").rotation_vector(), [0, 1, 0])
    assert parse_action("GRASP").is_gripper and parse_action("STILL").kind == "still"


moves = st.sampled_from(list(MOVE_DIRECTIONS))


@given(moves, moves)
def test_composites_valid_exactly_when_orthogonal(a, b):
    da, db = np.array(MOVE_DIRECTIONS[a]), np.array(MOVE_DIRECTIONS[b])
    orthogonal = np.abs(da).argmax() != np.abs(db).argmax()
    if orthogonal:
        action = parse_action(f"{a.value}+{b.value}")
        np.testing.assert_array_equal(action.translation_direction(), da + db)
    else:
        with pytest.raises(ActionParseError):
            parse_action(f"{a.value}+{b.value}")


@given(st.text(max_size=20))
def test_parser_never_crashes_on_junk(text):
    try:
        action = parse_action(text)
    except ActionParseError:
        return
    assert parse_action(action.token) == action
