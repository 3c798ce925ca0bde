"""The Gymnasium environments: registered ids, Gymnasium's own checker, the
CLI's placement per seed, sparse reward, termination and truncation."""

import dataclasses
import re
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from showharness_drake.cli import main
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.episode import run_episode
from showharness_drake.policy_registry import make_policy
from showharness_drake.gym_env import ShowHarnessEnv, action_table, env_id
from showharness_drake.tasks import TASKS, get_task
from showharness_drake.tasks.trial import prepare_trial

DOCS = Path(__file__).resolve().parents[1] / "docs" / "library.md"


def index_of(env, label):
    return [entry.label for entry in env.unwrapped.actions].index(label)


def test_every_task_has_a_registered_id_and_the_docs_list_each_one():
    documented = set(re.findall(r"`(showharness/\w+-v0)`", DOCS.read_text()))
    ids = {env_id(name) for name in TASKS}
    assert env_id("block_to_plate") == "showharness/BlockToPlate-v0"
    assert ids <= set(gymnasium.registry) and documented == ids
    assert env_id("pass_the_banana") in gymnasium.registry
    assert gymnasium.spec("showharness/CarrotGrasp45-v0").kwargs == {"task": "carrot_grasp_45"}


def test_the_action_table_follows_the_embodiment_the_task_and_the_condition(scenario):
    base = ShowHarnessEnv("block_to_plate", scenario)
    labels = [entry.label for entry in base.actions]
    assert labels[:7] == ["MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP", "MV_DOWN",
                          "MV_FWD@coarse"]
    assert labels[12:] == ["GRASP", "RELEASE", "DONE"] and base.action_space.n == 15
    carrot = ShowHarnessEnv("carrot_grasp_45", scenario)  # needs ROTATE units
    assert [e.label for e in carrot.actions][15:] == [
        "ROTATE_CW:x", "ROTATE_CCW:x", "ROTATE_CW:y", "ROTATE_CCW:y", "ROTATE_CW", "ROTATE_CCW"]
    diagonal = ShowHarnessEnv("block_to_plate", scenario, condition="diagonal_moves")
    composites = [e.label for e in diagonal.actions][15:]
    assert len(composites) == 24 and "MV_FWD+MV_LEFT" in composites
    assert "MV_LEFT+MV_DOWN@coarse" in composites and "MV_FWD+MV_BACK" not in composites
    assert [e.label for e in action_table(scenario.embodiment, rotation=False)] == labels
    assert base.observation_space["agentview"].shape == (256, 256, 3)
    assert base.observation_space["proprio"].shape == (6 + 1 + 7,)
    piper = ShowHarnessEnv("block_to_plate", "piper_sim")          # another embodiment: 6 joints
    assert piper.observation_space["proprio"].shape == (6 + 1 + 6,) and piper.action_space.n == 15


def test_gymnasiums_checker_passes():
    env = gymnasium.make("showharness/BlockToPlate-v0", render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # The one remark it makes: the proprioceptive Box is unbounded (poses, joints).
    remarks = {str(w.message) for w in caught if "infinity" not in str(w.message)}
    assert not remarks, remarks
    observation, _ = env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (256, 512, 3) and frame.dtype == np.uint8
    assert np.array_equal(frame[:, 256:], observation["wrist"])
    env.close()


def test_reset_with_a_seed_gives_the_clis_placement_for_that_seed(tmp_path, capsys):
    assert main(["sim", "--policy", "scripted", "--tokens", "DONE", "--seed", "3",
                 "--out", str(tmp_path / "cli")]) == 1
    placement = read_metadata(tmp_path / "cli")["placement"]
    env = gymnasium.make("showharness/BlockToPlate-v0")
    observation, info = env.reset(seed=3)
    assert info["seed"] == 3 and set(info["bodies"]) == set(placement)
    for name, pose in placement.items():
        assert np.allclose(info["bodies"][name][:2], pose["translation"][:2], atol=1e-4), name
    other, _ = env.reset(seed=4)
    assert not np.array_equal(other["agentview"], observation["agentview"])
    env.close()


def test_the_oracles_units_played_through_step_earn_the_sparse_reward(scenario, tmp_path):
    task = get_task("block_to_plate")
    trial = prepare_trial(scenario, task, seed=1)
    run_episode(trial, make_policy("oracle", trial), tmp_path / "oracle")
    played = read_episode(tmp_path / "oracle")
    # The paper's protocol: the oracle's own DONE ends the episode and earns the reward.
    assert played.success and played.steps[-1]["token"] == "DONE"
    step_names = {scenario.embodiment.fine_step: "", scenario.embodiment.coarse_step: "@coarse"}
    labels = [row["token"] + (step_names[row["step_size"]] if row["kind"] == "move" else "")
              for row in played.steps]

    # The oracle turns the hand to the block's yaw: offer the ROTATE units.
    env = gymnasium.make("showharness/BlockToPlate-v0", rotation=True, record_dir=tmp_path / "gym")
    observation, info = env.reset(seed=1)
    assert not info["success"]
    rewards = []
    for i, label in enumerate(labels):
        observation, reward, terminated, truncated, info = env.step(index_of(env, label))
        rewards.append(reward)
        moved = ("no_motion",) if label == "DONE" else ("ok", "clipped", "gripper")
        assert info["unit"] == label and info["status"] in moved
        assert terminated == (i == len(labels) - 1) and not truncated
    assert rewards == [0.0] * (len(labels) - 1) + [1.0]
    assert info["success"] and info["end"] == "success"
    block = np.array(info["bodies"]["block::block"])
    assert np.linalg.norm(block[:2] - np.array(info["bodies"]["plate::plate"][:2])) < 0.06
    assert observation["proprio"][6] > 0.05          # released: the fingers are open
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(0)
    env.close()
    (folder,) = (tmp_path / "gym").iterdir()
    recorded = read_episode(folder)
    assert recorded.complete and recorded.success
    assert [r["token"] for r in recorded.steps] == [r["token"] for r in played.steps]


def test_done_terminates_a_blocked_unit_is_reported_and_the_step_cap_truncates(scenario, tmp_path):
    capped = dataclasses.replace(scenario, decision=dataclasses.replace(scenario.decision,
                                                                        max_steps=5))
    env = ShowHarnessEnv("block_to_plate", capped, record_dir=tmp_path)
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(index_of(env, "DONE"))
    assert (reward, terminated, truncated, info["end"]) == (0.0, True, False, "done")

    env.reset(seed=0)                   # left unplayed: the next reset closes it
    x0 = env.reset(seed=0)[0]["proprio"][0]
    results = [env.step(index_of(env, "MV_BACK@coarse")) for _ in range(5)]
    statuses = [info["status"] for *_, info in results]
    # Home is 13.5 cm in front of the workspace's back face: three 4 cm steps fit.
    assert statuses[:3] == ["ok"] * 3 and statuses[3] == "blocked"
    assert "workspace" in results[3][4]["reason"]
    assert results[2][0]["proprio"][0] == pytest.approx(x0 - 0.12, abs=0.003)
    assert [r[3] for r in results] == [False] * 4 + [True]       # truncated at the cap
    assert not any(r[2] for r in results) and results[-1][4]["end"] == "step_cap"
    env.close()
    metas = [read_metadata(p) for p in sorted(tmp_path.iterdir())]
    # The episode left unplayed says so in its folder.
    assert [m["status"] for m in metas] == ["finished", "interrupted", "finished"]


def test_a_two_arm_rig_is_a_multidiscrete_over_its_arms():
    env = gymnasium.make("showharness/PassTheBanana-v0")   # the two-Piper rig by default
    inner = env.unwrapped
    assert [a.name for a in inner.arms] == ["left", "right"]
    assert isinstance(env.action_space, gymnasium.spaces.MultiDiscrete)
    labels = [e.label for e in inner.tables["left"]]
    assert labels[-1] == "STILL" and env.action_space.nvec.tolist() == [len(labels)] * 2
    check_env(env.unwrapped, skip_render_check=True)
    observation, _ = env.reset(seed=0)
    assert {"proprio_left", "proprio_right", "agentview", "left_wrist", "right_wrist"} <= set(observation)
    up, still = labels.index("MV_UP@coarse"), labels.index("STILL")
    left_z = observation["proprio_left"][2]
    observation, reward, terminated, truncated, info = env.step(np.array([up, still]))
    assert info["arms"]["left"]["unit"] == "MV_UP@coarse" and info["arms"]["right"]["unit"] == "STILL"
    assert observation["proprio_left"][2] - left_z == pytest.approx(0.04, abs=0.004)
    assert (reward, terminated, truncated) == (0.0, False, False)
    env.close()
