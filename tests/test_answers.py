import json

import pytest
from hypothesis import given, strategies as st

from showharness_drake.agent.answers import MalformedAnswer, parse_answer
from showharness_drake.agent.plan import Plan, PlanError

ALPHABET = ("MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP", "MV_DOWN", "GRASP", "RELEASE", "DONE")


def test_contract_with_plugin_fields():
    a = parse_answer('{"decision":"MV_LEFT","reasoning":"WRIST: NO. PLAN: MV_LEFT, MV_LEFT, MV_DOWN",'
                     '"stage_complete":true,"resolve":"left"}', ALPHABET)
    assert a.decision == "MV_LEFT" and a.wrist_visible is False and a.stage_complete
    assert a.plan == ("MV_LEFT", "MV_LEFT", "MV_DOWN") and a.resolve == "left" and not a.from_prose


def test_prose_fences_and_case():
    a = parse_answer('Sure!\n```json\n{"decision": " mv_down ", "reasoning": "WRIST: yes"}\n```', ALPHABET)
    assert a.decision == "MV_DOWN" and a.wrist_visible is True


def test_reasoning_model_prose_yields_the_final_unit():
    a = parse_answer("MV_LEFT would overshoot, MV_FWD is blocked... final answer: GRASP", ALPHABET)
    assert a.decision == "GRASP" and a.from_prose
    a = parse_answer("My decision: MV_UP, since MV_DOWN would hit the table.", ALPHABET)
    assert a.decision == "MV_UP"
    # An echo of the alphabet or a "not DONE yet" never ends the episode.
    for text in ["Options were MV_UP, GRASP, RELEASE, DONE", "We are not DONE yet"]:
        with pytest.raises(MalformedAnswer, match="DONE counts only"):
            parse_answer(text, ALPHABET)


@pytest.mark.parametrize("text,problem", [
    ("", "empty"), ("   ", "empty"), ('{"decision": "JUMP"}', "not one of"),
    ("no idea", "no JSON"), ('{"reasoning": "hm"} nothing', "no JSON"),
    ("MV_LEFTISH", "no JSON"),
])
def test_unusable_answers(text, problem):
    with pytest.raises(MalformedAnswer, match=problem):
        parse_answer(text, ALPHABET)


prose = st.text(alphabet=st.characters(blacklist_characters="{}", blacklist_categories=("Cs",)),
                max_size=40).filter(lambda s: not any(t in s.upper() for t in ALPHABET))


@given(prose, st.sampled_from(ALPHABET), prose, st.text(max_size=30))
def test_contract_is_found_anywhere_in_prose(before, token, after, reasoning):
    body = json.dumps({"decision": token, "reasoning": reasoning})
    assert parse_answer(before + body + after, ALPHABET).decision == token


@given(prose)
def test_prose_without_a_unit_never_parses(text):
    with pytest.raises(MalformedAnswer):
        parse_answer(text, ALPHABET)


def test_plan_validation_and_branches():
    stage = {"id": "g", "target": "block", "affordance": "body", "motion": "GRASP",
             "description": "d", "completion": "c"}
    with pytest.raises(PlanError, match="subgoals"):
        Plan.from_json({"steps": []}, allow_branches=False)
    with pytest.raises(PlanError, match="lacks"):
        Plan.from_json({"subgoals": [{"id": "x"}]}, allow_branches=False)
    branch = {"id": "which", "question": "which cup?", "options": {"left": [dict(stage, id="l")],
                                                                 "right": [dict(stage, id="r")]}}
    with pytest.raises(PlanError, match="situated"):
        Plan.from_json({"subgoals": [branch]}, allow_branches=False)
    plan = Plan.from_json({"subgoals": [stage, branch, dict(stage, id="end", motion="RETREAT")]},
                          allow_branches=True)
    plan.advance()
    assert plan.current() is None and plan.open_branch().question == "which cup?"
    assert not plan.resolve("middle") and plan.resolve("right")
    assert plan.current().id == "r" and [i.id for i in plan.items] == ["g", "r", "end"]
    plan.advance()
    assert plan.current().id == "end" and plan.roll_back_to_grasp() and plan.current().id == "r"


def test_dual_arm_joint_form():
    from showharness_drake.agent.answers import parse_dual_answer
    a = parse_dual_answer('both: {"left": "mv_fwd", "right": "STILL", "reasoning": "right idle"}', ALPHABET)
    assert (a.left, a.right) == ("MV_FWD", "STILL")
    with pytest.raises(MalformedAnswer, match='"right" is missing'):
        parse_dual_answer('{"left": "GRASP"}', ALPHABET)
    with pytest.raises(MalformedAnswer, match="left arm"):
        parse_dual_answer('{"left": "WAVE", "right": "STILL"}', ALPHABET)


def test_dual_arm_contract_round_trips():
    from showharness_drake.agent.answers import parse_dual_answer
    from showharness_drake.agent.vlm_policy import dual_arm_contract
    contract = dual_arm_contract(ALPHABET)
    assert "MV_FWD, MV_BACK" in contract and contract.rstrip().endswith('"reasoning":"one visual sentence"}')
    example = contract.split("Return JSON only: ", 1)[1].replace("ONE_ACTION", "GRASP", 1).replace(
        "ONE_ACTION", "STILL")
    assert parse_dual_answer(example, ALPHABET) == parse_dual_answer(
        '{"left":"GRASP","right":"STILL","reasoning":"one visual sentence"}', ALPHABET)
