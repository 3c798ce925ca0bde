import json

import pytest
from hypothesis import given, strategies as st

from showharness_drake.agent.answers import MalformedAnswer, parse_answer
from showharness_drake.agent.plan import Plan, PlanError


def plan_from_json(data, allow_questions: bool) -> Plan:
    return Plan(Plan.items_from_json(data, allow_questions))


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


def test_plan_validation_and_questions():
    stage = {"id": "g", "target": "block", "affordance": "body", "motion": "GRASP",
             "description": "d", "completion": "c"}
    with pytest.raises(PlanError, match="subgoals"):
        plan_from_json({"steps": []}, allow_questions=False)
    with pytest.raises(PlanError, match="lacks"):
        plan_from_json({"subgoals": [{"id": "x"}]}, allow_questions=False)
    question = {"id": "which", "question": "which cup hides the block?",
                "options": ["left", "middle", "right"]}
    with pytest.raises(PlanError, match="situated"):
        plan_from_json({"subgoals": [question]}, allow_questions=False)
    with pytest.raises(PlanError, match="options"):
        plan_from_json({"subgoals": [dict(question, options={"left": [stage]})]}, allow_questions=True)
    with pytest.raises(PlanError, match="only one question"):
        plan_from_json({"subgoals": [question, dict(question, id="again")]}, allow_questions=True)
    plan = plan_from_json({"subgoals": [stage, dict(stage, id="lift", motion="LIFT"), question]},
                          allow_questions=True)
    assert not plan.on_last_stage and plan.open_question().options == ("left", "middle", "right")
    plan.advance()
    assert not plan.on_last_stage
    plan.advance()
    assert plan.current() is None and plan.open_question().question == "which cup hides the block?"
    plan.advance()   # a question is passed only by answering it
    assert plan.index == 2 and [s.id for s in plan.completed()] == ["g", "lift"]
    plan.replace_rest(Plan.items_from_json({"subgoals": [dict(stage, id="r"),
                                                         dict(stage, id="end", motion="RETREAT")]},
                                           allow_questions=True))
    assert plan.current().id == "r" and [i.id for i in plan.items] == ["g", "lift", "r", "end"]
    assert plan.open_question() is None
    plan.advance()
    assert plan.current().id == "end" and plan.on_last_stage
    assert plan.roll_back_to_grasp() and plan.current().id == "r"
    # A question without foreseen answers is fine: the images will tell.
    assert plan_from_json({"subgoals": [{"id": "q", "question": "is the block visible?"}]},
                          allow_questions=True).open_question().options == ()


def test_learned_symbols_and_the_near_check():
    a = parse_answer('{"decision":"A3","reasoning":"NEAR: no","learned":{"A3":" moved left "}}',
                     ("A1", "A2", "A3"))
    assert a.learned == {"A3": "moved left"} and a.wrist_visible is False
    assert parse_answer('{"decision":"A3","learned":"nothing"}', ("A3",)).learned == {}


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
