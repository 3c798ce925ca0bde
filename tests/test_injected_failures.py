"""Recovery demonstrations (`oracle:recover`): the injection schedule, the
option's parsing, and one recorded collection whose episode carries an
injected failure, recovered, with its units marked."""


import numpy as np
import pytest

from test_oracle import FRANKA_HAND, KinematicWorld, play

from showharness_drake.eval.results import read_results
from showharness_drake.actions import Unit
from showharness_drake.agent.policies import OraclePolicy
from showharness_drake.agent.policies.injected_failures import (
    FAILURE_KINDS, MISSED_GRASP, SLIP, FailureSchedule, miss_offset_cells)
from showharness_drake.cli import main
from showharness_drake.data.episodes import find_episodes, read_episode
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.policy_registry import OracleOptions, UnknownPolicyError, entry
from showharness_drake.tasks import get_task


def draws(rate, seed, n=40, salt=0):
    schedule = FailureSchedule(rate, salt=salt)
    schedule.reset(seed)
    return [schedule.draw() for _ in range(n)]


def test_the_schedule_is_seeded_by_the_trial_and_keeps_its_rate():
    assert draws(0.5, 7) == draws(0.5, 7)                 # reproducible
    assert draws(0.5, 7) != draws(0.5, 8)                 # another trial, other draws
    assert draws(0.5, 7, salt=1) != draws(0.5, 7)         # the other arm of a rig
    assert draws(0.0, 7) == [None] * 40
    every = [k for seed in range(20) for k in draws(1.0, seed, n=5)]
    assert None not in every and set(every) == set(FAILURE_KINDS)
    hits = sum(k is not None for seed in range(50) for k in draws(0.3, seed, n=10))
    assert 100 < hits < 200                               # about 30 % of 500 goals
    # The same goals fail at a higher rate: one goal's kind does not move the rest.
    low, high = draws(0.2, 3), draws(0.6, 3)
    assert all(h is not None for lo, h in zip(low, high) if lo is not None)
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match="between 0 and 1"):
            FailureSchedule(bad)
    with pytest.raises(ValueError, match="choose from"):
        FailureSchedule(0.5, kinds=("telekinesis",))


@pytest.mark.parametrize("fingers", [(1.0, 0.0), (0.0, 1.0), (0.8, 0.6), (-0.3, 0.95)])
@pytest.mark.parametrize("footprint", [0.02, 0.03, 0.09])
def test_a_missed_grasp_closes_beside_the_object_across_the_fingers(fingers, footprint):
    semantic = ((-1.0, 0.0), (0.0, 1.0))                  # the Piper's forward and left
    offsets = miss_offset_cells(fingers, footprint, 0.02, semantic)
    assert len(offsets) == 2 and offsets[0] == tuple(-v for v in offsets[1])
    for a, b in offsets:
        world = a * np.array(semantic[0]) + b * np.array(semantic[1])
        along = abs(float(np.dot(world, fingers))) / np.linalg.norm(world)
        assert along <= np.sqrt(0.5) + 1e-9                # more across the fingers than along
        assert np.linalg.norm(world) >= footprint + 0.02   # clear of the object


@pytest.mark.parametrize("task_name", ["block_to_plate", "banana_to_plate", "tennis_ball_to_plate"])
def test_every_injected_failure_is_recovered_in_a_kinematic_world(task_name):
    spec, task = EmbodimentSpec(hand=FRANKA_HAND), get_task(task_name)
    seen = set()
    for seed in range(8):
        world = KinematicWorld(task, seed, spec)
        oracle = OraclePolicy.for_task(spec, task, failures=FailureSchedule(1.0))
        oracle.reset(task.instruction, seed)
        decisions = play(world, oracle, limit=120)
        assert decisions[-1].actions[0].unit is Unit.DONE and decisions[-1].reasoning == "task complete"
        [failure] = oracle.stats()["injected_failures"]
        seen.add(failure["kind"])
        injected = [i for i, d in enumerate(decisions) if d.info.get("injected")]
        recovered = [i for i, d in enumerate(decisions) if d.info.get("recovery")]
        assert injected[-1] == failure["step"] and recovered == [failure["step"] + 1]
        body = task.bodies[0]
        placed = world.poses[body].translation()[:2] - world.poses["plate::plate"].translation()[:2]
        assert world.held is None and np.linalg.norm(placed) < 0.075
    assert seen == set(FAILURE_KINDS)


def test_oracle_recover_parses_rates_and_refuses_bad_ones():
    arg = entry("oracle").from_arg
    assert arg("") == OracleOptions()
    assert arg("recover") == OracleOptions(failure_rate=0.5)
    assert arg("recover=0.25") == OracleOptions(failure_rate=0.25)
    assert arg("fine,recover=1") == OracleOptions(fine_only=True, failure_rate=1.0)
    for bad in ("recover=0", "recover=2", "recover=lots", "coarse", "fine=1"):
        with pytest.raises(UnknownPolicyError, match="oracle:"):
            arg(bad)


@pytest.mark.slow
def test_dataset_collect_records_recovery_episodes_with_the_failures_marked(tmp_path, capsys):
    out = tmp_path / "recovery"
    assert main(["dataset", "collect", "--scenario", "piper_sim", "--task", "block_to_plate",
                 "--policy", "oracle:recover=1", "--episodes", "1", "--seed", "3",
                 "--out", str(out)]) == 0
    [episode] = find_episodes(out)
    assert episode.success
    injected = episode.metadata["result"]["policy_stats"]["injected_failures"]
    assert len(injected) == 1 and injected[0]["kind"] in (MISSED_GRASP, SLIP)
    rows = read_episode(episode.path).steps
    marked = [r for r in rows if r["info"].get("injected")]
    recovery = [r for r in rows if r["info"].get("recovery")]
    assert marked and marked[-1]["step"] == injected[0]["step"]
    assert [r["token"] for r in recovery] == ["RELEASE"]
    assert recovery[0]["step"] == injected[0]["step"] + 1
    # After the recovery the object is grasped again and placed.
    assert [r["token"] for r in rows if r["step"] > recovery[0]["step"]].count("GRASP") == 1
    row = read_results(out / "results.jsonl")[0]
    assert row["policy"] == "oracle:recover=1"
