"""FT conditioning (Sec. 5.3): P_min optionally carries the current subtask or
the task outline, from the demonstrations' recorded subtasks in training and
from the planner at inference, the same line both times; a run trained
without it prompts exactly as before."""

import json
import shutil

import numpy as np
import pytest
from pydrake.math import RigidTransform

from fake_providers import FakeOpenAIServer
from ft_helpers import record_demos, tiny_checkpoint, tiny_config
from showharness_drake.agent.minimal_prompt import condition_line, minimal_prompt
from showharness_drake.agent.policy import Observation, Proprioception
from showharness_drake.agent.vlm_settings import VlmSettings
from showharness_drake.config_errors import ConfigError
from showharness_drake.data.episodes import read_episode
from showharness_drake.eval.results import read_results
from showharness_drake.train.config import TrainConfig
from showharness_drake.train.samples import DatasetError, load_dataset

PLAN = {"subgoals": [
    {"id": "grasp", "target": "block", "affordance": "block body", "motion": "GRASP",
     "description": "close on the block", "completion": "block between the fingers"},
    {"id": "place", "target": "plate", "affordance": "plate centre", "motion": "PLACE",
     "description": "set it down", "completion": "block on the plate"}]}


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    return record_demos(load_scenario(DEFAULT_SCENARIO), tmp_path_factory.mktemp("demos"), [0])


def test_the_condition_is_one_line_after_the_task_and_none_is_the_papers_text():
    plain = minimal_prompt("Put the block on the plate.", ["MV_UP"])
    assert minimal_prompt("Put the block on the plate.", ["MV_UP"], condition="") == plain
    for kind, line in (("subtask", "Current subtask: GRASP: block"),
                       ("outline", "Task outline: GRASP: block")):
        text = minimal_prompt("Put the block on the plate.", ["MV_UP"],
                              condition=condition_line(kind, "GRASP: block"))
        lines = text.splitlines()
        assert lines[lines.index("Task: Put the block on the plate.") + 1] == line
        lines.remove(line)
        assert lines == plain.splitlines()
    assert condition_line("none", "anything") == ""
    with pytest.raises(ConfigError, match="train.condition_on"):
        TrainConfig(condition_on="stage").validate()


def test_samples_carry_the_subtask_of_their_step_and_a_done_where_it_ends(demos):
    episode = read_episode(demos / "seed0")
    subtasks = [row["info"]["subtask"] for row in episode.steps]
    order = [s for i, s in enumerate(subtasks) if i == 0 or s != subtasks[i - 1]]
    assert order == ["GRASP: block", "PLACE: plate", "RETREAT: plate"]
    samples = load_dataset([demos], condition_on="subtask").samples
    moves = [s for s in samples if s.answer != "DONE"]
    assert [s.answer for s in moves] == [row["token"] for row in episode.steps]
    assert [s.condition for s in moves] == [f"Current subtask: {s}" for s in subtasks]
    # A DONE on the frames where a subtask is complete, under that subtask, then the
    # terminal DONE under the last one.
    dones = [(i, s) for i, s in enumerate(samples) if s.answer == "DONE"]
    assert [s.condition for _, s in dones] == [f"Current subtask: {s}" for s in order]
    for i, done in dones[:-1]:
        assert samples[i + 1].images == done.images and samples[i + 1].condition != done.condition
    text = samples[0].messages(("MV_UP", "DONE"))[0]["content"][-1]["text"]
    assert "Task: Pick up the red block and put it on the plate.\nCurrent subtask: GRASP: block\n" in text
    outline = load_dataset([demos], condition_on="outline").samples
    assert {s.condition for s in outline} == {
        "Task outline: 1. GRASP: block; 2. PLACE: plate; 3. RETREAT: plate"}
    assert [s.answer for s in outline] == [s.answer for s in load_dataset([demos]).samples]
    assert {s.condition for s in load_dataset([demos]).samples} == {""}


def test_demonstrations_without_subtasks_are_refused_by_episode_and_step(demos, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(demos, copy)
    steps = copy / "seed0" / "steps.jsonl"
    rows = [json.loads(line) for line in steps.read_text().splitlines()]
    del rows[3]["info"]["subtask"]
    steps.write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.raises(DatasetError, match=r"seed0: step 3 records no subtask"):
        load_dataset([copy], condition_on="outline")
    assert load_dataset([copy]).samples            # without a condition nothing is needed
    sft = tmp_path / "rows.jsonl"
    sft.write_text("")
    with pytest.raises(DatasetError, match="sft JSONL row carries none"):
        load_dataset([sft], condition_on="subtask")


def _observation(episode, step):
    row = episode.steps[step]
    pose = RigidTransform([0.4, 0, 0.3])
    proprio = Proprioception(pose, pose, 0.08, False, np.zeros(7), np.zeros(6))
    images = {v: episode.frame(row, v) for v in ("agentview", "wrist")}
    return Observation(step, 0.0, episode.instruction, images, proprio, ())


def test_a_conditioned_run_prompts_with_the_planners_stage_at_inference(demos, tmp_path):
    from showharness_drake.train.loop import train
    from showharness_drake.train.policy import FtModelError, FtPolicy, make_ft_policy
    run = tmp_path / "run"
    train(tiny_config(tiny_checkpoint(tmp_path / "tiny"), [demos], run, max_steps=1,
                      condition_on="subtask"))
    assert json.loads((run / "ft_config.json").read_text())["condition_on"] == "subtask"
    with pytest.raises(FtModelError, match="--condition-on subtask"):
        FtPolicy(run)
    episode = read_episode(demos / "seed0")
    planner_prompts = []

    def model(request):
        planner_prompts.append(FakeOpenAIServer.request_text(request))
        return json.dumps(PLAN)

    calls = []
    with FakeOpenAIServer(model) as server:
        policy = make_ft_policy(str(run), planner=VlmSettings(
            backend="vllm", base_url=server.base_url, model="planner"))
        policy.attach_logs(calls.append, lambda record: None)
        policy.reset(episode.instruction, 0)
        for step in (0, 1):
            policy.decide(_observation(episode, step))
    assert len(planner_prompts) == 1 and "ROLE: SubgoalPlanner" in planner_prompts[0]
    controller = [c for c in calls if c["role"] == "controller"]
    assert controller[0]["condition"] == "Current subtask: GRASP: block"
    # A DONE under the first stage moves the next ask on to the second.
    for before, after in zip(controller, controller[1:]):
        if before["chosen"] == "DONE" and before["condition"].endswith("GRASP: block"):
            assert after["step"] == before["step"] and after["condition"].endswith("PLACE: plate")
    assert {c["role"] for c in calls} == {"planner", "controller"}
    # A run trained without a condition keeps its plain P_min and needs no planner.
    config = json.loads((run / "ft_config.json").read_text())
    del config["condition_on"]
    (run / "ft_config.json").write_text(json.dumps(config))
    plain, logged = FtPolicy(run), []
    plain.attach_logs(logged.append, lambda record: None)
    plain.decide(_observation(episode, 0))
    assert len(logged) == 1 and "condition" not in logged[0]


@pytest.mark.slow     # loads torch and transformers
def test_the_train_flag_sets_the_condition_and_bad_input_is_one_error(tmp_path, capsys):
    from showharness_drake.cli import main
    sft = tmp_path / "rows.jsonl"
    sft.write_text("")
    assert main(["train", "--data", str(sft), "--condition-on", "outline",
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --data") and "--condition-on outline" in err[0]
    assert not (tmp_path / "run").exists()
    with pytest.raises(SystemExit) as exit_:
        main(["train", "--data", str(sft), "--condition-on", "stage"])
    assert exit_.value.code == 2


@pytest.mark.slow     # a tiny conditioned run trained, then an eval trial
def test_eval_gives_an_ft_column_its_planner_and_without_one_refuses_before_any_trial(
        demos, tmp_path, capsys):
    from showharness_drake.cli import main
    from showharness_drake.train.loop import train
    run = tmp_path / "run"
    train(tiny_config(tiny_checkpoint(tmp_path / "tiny"), [demos], run, max_steps=1,
                      condition_on="outline"))
    capsys.readouterr()                  # training's own output
    short = ["--suite", "smoke", "--trials", "1", "--scenario-text", "{decision: {max_steps: 2}}"]
    # No planner: one error naming the column form, and nothing run.
    out = tmp_path / "eval_none"
    assert main(["eval", *short, "--policy", f"ft:{run}", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: policy ") and "--condition-on outline" in err[0]
    assert f"ft:{run},planner=PROFILE" in err[0]
    assert not (out / "results.jsonl").exists()
    for bad, words in ((f"ft:{run},planer=x", "planner=PROFILE"), (f"ft:{run},planner=", "got")):
        assert main(["eval", *short, "--policy", bad, "--out", str(tmp_path / "bad")]) == 2
        assert words in capsys.readouterr().err
    # A planner named in the column: it is asked, and the controller prompted with its outline.
    planner_prompts = []

    def model(request):
        planner_prompts.append(FakeOpenAIServer.request_text(request))
        return json.dumps(PLAN)

    out = tmp_path / "eval"
    with FakeOpenAIServer(model) as server:
        profile = tmp_path / "planner.yaml"
        profile.write_text(f"provider: vllm\nbase_url: {server.base_url}\nmodel: planner\n"
                           "api_key_env: null\neffort: null\nimage_size: 64\nmax_retries: 0\n")
        code = main(["eval", *short, "--policy", f"ft:{run},planner={profile}", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    [row] = read_results(out / "results.jsonl")
    assert row["reason"] != "error" and row["policy"] == f"ft:{run},planner={profile}", row
    assert len(planner_prompts) == 1 and "ROLE: SubgoalPlanner" in planner_prompts[0]
    calls = [json.loads(line) for line in (out / row["episode"] / "calls.jsonl").read_text().splitlines()]
    controller = [c for c in calls if c["role"] == "controller"]
    assert controller and all(c["condition"].startswith("Task outline:") for c in controller)
