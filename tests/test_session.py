"""EpisodeSession: an episode advanced in pieces, fed from outside the diagram
(the mechanism GUMI and the Gymnasium environment drive the arm through)."""


import numpy as np
import pytest

from showharness_drake.actions import parse_action
from showharness_drake.agent.policies.queued import QueuedPolicy
from showharness_drake.agent.policy import Decision
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.episode import EpisodeSession, run_episode
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial


def unit(token, step="fine"):
    return Decision((parse_action(token),), step)


def test_a_queued_policy_pauses_the_simulation_until_it_is_given_a_unit(scenario, tmp_path):
    policy = QueuedPolicy("human")
    out = tmp_path / "episode"
    with EpisodeSession(prepare_trial(scenario, get_task("block_to_plate")), policy,
                        out) as session:
        assert session.advance() is False            # paused before the first unit
        assert session.history() == () and policy.last_observation is not None
        start_z = policy.last_observation.proprio.ee_pose.translation()[2]
        paused_at = session.context.get_time()
        assert session.advance() is False            # nothing queued: still paused, no unit
        assert session.history() == ()
        policy.submit(unit("MV_UP", "coarse"))
        assert session.advance() is False            # the unit ran, settled, paused again
        (entry,) = session.history()
        assert entry.action.token == "MV_UP" and session.context.get_time() > paused_at + 0.1
        z = policy.last_observation.proprio.ee_pose.translation()[2]
        assert abs(z - start_z - 0.04) < 0.003
        frames = session.frames()
        assert set(frames) == {"agentview", "wrist"} and frames["wrist"].shape == (256, 256, 3)
        policy.submit(unit("DONE"))
        assert session.advance() is True
        result = session.finish()
    assert result.reason == "done" and result.steps == 2
    rows = read_episode(out).steps
    assert [r["token"] for r in rows] == ["MV_UP", "DONE"]
    assert rows[0]["arm"] == "franka" and len(rows[0]["joint_positions"]) == 7
    # The grounded setpoint: 4 cm above where the unit started.
    assert np.isclose(rows[0]["ee_target"][2] - rows[0]["ee_pose"][2], 0.04, atol=0.002)
    assert read_metadata(out)["status"] == "finished"


def test_a_session_left_unfinished_is_closed_as_interrupted(scenario, tmp_path):
    policy = QueuedPolicy()
    out = tmp_path / "episode"
    with EpisodeSession(prepare_trial(scenario, get_task("block_to_plate")), policy,
                        out) as session:
        policy.submit(unit("MV_LEFT"))
        session.advance()
    meta = read_metadata(out)
    assert meta["status"] == "interrupted" and meta["steps_recorded"] == 1


def test_run_episode_refuses_a_policy_that_pauses(scenario):
    with pytest.raises(RuntimeError, match="AwaitingInput"):
        run_episode(prepare_trial(scenario, get_task("block_to_plate")), QueuedPolicy())
