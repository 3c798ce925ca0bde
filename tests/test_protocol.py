"""The episode protocol (protocol.py): by default an episode runs until the
policy says DONE (every arm of a rig) or the step cap, and success is the
task's predicate once DONE has settled; --stop-on-success ends it at the first
success. Short scripted episodes on a task whose predicate is "the hand is
open" (it holds from the start, so stopping on success ends it before the
first unit; GRASP spoils it), one oracle pick-and-place, and eval's
recorded field and resume check."""

import dataclasses
import json

import pytest

from showharness_drake.tasks.trial import prepare_trial
from showharness_drake.agent.policies import OraclePolicy, ScriptedPolicy
from showharness_drake.agent.policies.independent import IndependentArms
from showharness_drake.agent.policy import Decision, Policy
from showharness_drake.actions import Unit, parse_action
from showharness_drake.cli import main
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.episode import run_episode
from showharness_drake.eval import EvalError, Cell, read_results, run_suite
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.protocol import EpisodeProtocol
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task

UNTIL_DONE, STOP = EpisodeProtocol.UNTIL_DONE, EpisodeProtocol.STOP_ON_SUCCESS


def hands_open(state) -> bool:
    hands = state.hands.values() or [state]
    return all(h.gripper_width >= 0.85 * h.gripper_open_width for h in hands)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(DEFAULT_SCENARIO)


def open_hand_task(name="block_to_plate", cap=None):
    return dataclasses.replace(get_task(name), success=hands_open, max_steps=cap)


def play(scenario, task, tokens, protocol, out):
    return run_episode(prepare_trial(scenario, task), ScriptedPolicy(tokens), out, protocol=protocol)


@pytest.mark.parametrize("tail, until_done", [
    (["GRASP"], False),             # spoiled, then DONE: a failure
    (["GRASP", "RELEASE"], True),   # spoiled and mended before DONE: judged at DONE
])
def test_success_is_the_predicate_after_done_not_the_first_time_it_held(scenario, tmp_path, tail,
                                                                        until_done):
    task = open_hand_task()
    tokens = ["MV_UP"] + tail
    paper = play(scenario, task, tokens, UNTIL_DONE, tmp_path / "paper")
    assert paper.success is until_done
    assert paper.reason == ("success" if until_done else "done")
    assert paper.steps == len(tokens) + 1           # every unit ran, DONE last
    assert [s["token"] for s in read_episode(tmp_path / "paper").steps][-1] == "DONE"
    early = play(scenario, task, tokens, STOP, tmp_path / "early")
    assert (early.success, early.reason, early.steps) == (True, "success", 0)


def test_done_before_success_fails_under_either_protocol(scenario, tmp_path):
    task = get_task("block_to_plate")
    for protocol in EpisodeProtocol:
        result = play(scenario, task, [], protocol, tmp_path / protocol.value)
        assert (result.success, result.reason, result.steps) == (False, "done", 1), protocol
        assert "DONE" in result.detail


def test_the_step_cap_is_a_failure_even_where_the_predicate_holds(scenario, tmp_path):
    task = open_hand_task(cap=3)
    tokens = ["MV_UP", "MV_DOWN"] * 3                # never DONE within the cap
    paper = play(scenario, task, tokens, UNTIL_DONE, tmp_path / "paper")
    assert (paper.success, paper.reason, paper.steps) == (False, "step_cap", 3)
    assert "success check held, but the policy never said DONE" in paper.detail
    early = play(scenario, task, tokens, STOP, tmp_path / "early")
    assert (early.success, early.reason, early.steps) == (True, "success", 0)
    assert read_metadata(tmp_path / "paper")["protocol"] == "until_done"
    assert read_metadata(tmp_path / "early")["protocol"] == "stop_on_success"
    assert read_metadata(tmp_path / "early")["result"]["protocol"] == "stop_on_success"


@pytest.mark.slow
def test_a_rig_episode_ends_when_both_arms_said_done(tmp_path):
    rig = load_scenario("agilex_dual_sim")
    task = open_hand_task("tidy_the_table")
    policy = lambda: IndependentArms({"left": ScriptedPolicy(["MV_UP"]),
                                      "right": ScriptedPolicy(["MV_UP", "MV_DOWN"])})
    paper = run_episode(prepare_trial(rig, task), policy(), tmp_path / "paper", protocol=UNTIL_DONE)
    # left: MV_UP DONE STILL; right: MV_UP MV_DOWN DONE
    assert (paper.success, paper.reason, paper.steps) == (True, "success", 3)
    rows = read_episode(tmp_path / "paper").steps
    assert [r["token"] for r in rows if r["arm"] == "left"] == ["MV_UP", "DONE", "STILL"]
    early = run_episode(prepare_trial(rig, task), policy(), tmp_path / "early", protocol=STOP)
    assert (early.success, early.steps) == (True, 0)


class SpoilsAfterOracle(Policy):
    """The oracle's pick-and-place, then the hand closes again before DONE."""

    name = "oracle_then_grasp"
    privileged = True

    def __init__(self, oracle: OraclePolicy):
        self._oracle = oracle

    def reset(self, task, seed):
        self._oracle.reset(task, seed)
        self._tail = [Unit.GRASP]

    def decide(self, observation):
        decision = self._oracle.decide(observation)
        if decision.actions[0].unit is Unit.DONE and self._tail:
            return Decision((parse_action(self._tail.pop().value),), "fine", "spoil it")
        return decision


@pytest.mark.slow
def test_a_placed_block_spoiled_before_done_fails_and_counts_only_when_stopping_early(
        scenario, tmp_path):
    task = get_task("block_to_plate")
    make = lambda: SpoilsAfterOracle(OraclePolicy.for_task(scenario.embodiment, task))
    paper = run_episode(prepare_trial(scenario, task, seed=1), make(), tmp_path / "paper")
    tokens = [s["token"] for s in read_episode(tmp_path / "paper").steps]
    assert tokens[-3:] == ["MV_UP", "GRASP", "DONE"]
    assert (paper.success, paper.reason) == (False, "done")
    early = run_episode(prepare_trial(scenario, task, seed=1), make(), tmp_path / "early", protocol=STOP)
    assert (early.success, early.reason, early.steps) == (True, "success", len(tokens) - 2)


def _eval(out, *extra):
    return main(["eval", "--suite", "smoke", "--policy", "scripted:DONE", "--trials", "1",
                 "--out", str(out), *extra])


@pytest.mark.slow
def test_eval_records_the_protocol_and_refuses_to_resume_under_the_other(tmp_path, capsys):
    out = tmp_path / "run"
    assert _eval(out) == 0
    rows = read_results(out / "results.jsonl")
    assert [r["protocol"] for r in rows] == ["until_done"]
    run = json.loads((out / "run.json").read_text())
    assert run["protocol"] == "until_done" and run["invocations"][0]["protocol"] == "until_done"
    assert "Protocol: until_done" in (out / "summary.md").read_text()
    before = (out / "results.jsonl").read_bytes(), (out / "run.json").read_bytes()
    capsys.readouterr()
    assert _eval(out, "--stop-on-success") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert "until_done protocol, not stop_on_success" in err[0]
    assert ((out / "results.jsonl").read_bytes(), (out / "run.json").read_bytes()) == before
    assert _eval(out) == 0                               # the same protocol resumes


def test_a_run_folder_from_before_the_protocol_was_recorded_stopped_on_success(tmp_path):
    out = tmp_path / "run"
    run_suite([Cell("block_to_plate")], ["scripted:DONE"], 1, 0, 1, out, progress=False,
              protocol=STOP)
    run_file = out / "run.json"
    run = json.loads(run_file.read_text())
    del run["protocol"]
    run_file.write_text(json.dumps(run))
    rows = [{k: v for k, v in r.items() if k != "protocol"}
            for r in read_results(out / "results.jsonl")]
    (out / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.raises(EvalError, match="stop_on_success protocol, not until_done"):
        run_suite([Cell("block_to_plate")], ["scripted:DONE"], 1, 0, 1, out, progress=False)
    again = run_suite([Cell("block_to_plate")], ["scripted:DONE"], 1, 0, 1, out, progress=False,
                      protocol=STOP)
    assert again.ran == 0 and again.reused == 1


def test_rows_of_the_other_protocol_in_results_are_refused(tmp_path):
    out = tmp_path / "run"
    run_suite([Cell("block_to_plate")], ["scripted:DONE"], 1, 0, 1, out, progress=False)
    row = dict(read_results(out / "results.jsonl")[0], protocol="stop_on_success", trial=5)
    with open(out / "results.jsonl", "a") as f:
        f.write(json.dumps(row) + "\n")
    with pytest.raises(EvalError, match="results.jsonl holds a run under the stop_on_success"):
        run_suite([Cell("block_to_plate")], ["scripted:DONE"], 1, 0, 1, out, progress=False)


@pytest.mark.slow
def test_sim_takes_the_flag_and_dataset_collect_stops_on_success_by_default(tmp_path, capsys):
    assert main(["sim", "--policy", "scripted", "--tokens", "DONE", "--stop-on-success",
                 "--out", str(tmp_path / "sim")]) == 1
    assert read_metadata(tmp_path / "sim")["protocol"] == "stop_on_success"
    for flags, protocol in (([], "stop_on_success"), (["--until-done"], "until_done")):
        out = tmp_path / f"collect_{protocol}"
        assert main(["dataset", "collect", "--policy", "scripted:DONE", "--episodes", "1",
                     "--keep-failed", "--out", str(out), *flags]) == 0
        assert [r["protocol"] for r in read_results(out / "results.jsonl")] == [protocol]


def test_the_eval_resume_line_keeps_the_protocol():
    from pathlib import Path

    from showharness_drake.cli import build_parser
    from showharness_drake.commands.eval import resume_command

    for flags in ([], ["--stop-on-success"]):
        args = build_parser().parse_args(["eval", "--out", "o", *flags])
        again = build_parser().parse_args(resume_command(args, Path("o")))
        assert again.stop_on_success is bool(flags)
