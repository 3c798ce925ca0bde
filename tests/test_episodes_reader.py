"""The episode reader: what the recorder wrote, read back through one function."""


import numpy as np
import pytest

from showharness_drake.agent.policies import ScriptedPolicy
from showharness_drake.data.episodes import NotAnEpisodeError, find_episodes, read_episode
from showharness_drake.episode import run_episode
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    out = tmp_path_factory.mktemp("ep") / "one"
    run_episode(prepare_trial(load_scenario(DEFAULT_SCENARIO), get_task("block_to_plate")),
                ScriptedPolicy(["MV_UP", "MV_LEFT@coarse"]), out)
    return out


def test_reads_what_the_recorder_wrote(recorded):
    episode = read_episode(recorded)
    assert episode.task == "block_to_plate" and episode.views == ["agentview", "wrist"]
    assert [s["token"] for s in episode.steps] == ["MV_UP", "MV_LEFT", "DONE"]
    assert episode.complete and episode.success is False
    frame = episode.frame(0, "wrist")
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    # Frames are read back as the RGB the policy saw: the recorder logged their hash.
    import hashlib
    assert hashlib.sha256(frame.tobytes()).hexdigest() == \
        episode.steps[0]["frame_pixel_sha256"]["wrist"]
    assert episode.final_frame("agentview").shape == (256, 256, 3)


def test_a_torn_last_row_is_dropped_and_reported(recorded, tmp_path):
    import shutil
    copy = tmp_path / "torn"
    shutil.copytree(recorded, copy)
    text = (copy / "steps.jsonl").read_text()
    (copy / "steps.jsonl").write_text(text[: len(text) - 40])
    episode = read_episode(copy)
    assert len(episode.steps) == 2 and episode.truncated_tail and not episode.complete


def test_a_folder_that_is_not_an_episode_is_named(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(NotAnEpisodeError, match=str(tmp_path)):
        read_episode(tmp_path)
    with pytest.raises(NotAnEpisodeError, match="holds no episode"):
        find_episodes(tmp_path)


def test_find_episodes_walks_a_tree(recorded, tmp_path):
    import shutil
    for name in ("a/1", "b/2"):
        shutil.copytree(recorded, tmp_path / name)
    assert [e.path.relative_to(tmp_path).as_posix() for e in find_episodes(tmp_path)] == ["a/1", "b/2"]


def test_typed_rows_carry_what_the_dicts_carry(recorded):
    from showharness_drake.records import RecordedStep
    episode = read_episode(recorded)
    assert len(episode.records) == len(episode.steps)
    for record, row in zip(episode.records, episode.steps):
        assert isinstance(record, RecordedStep)
        assert record.token == row["token"] and record.step == row["step"]
        assert record.ee_pose == tuple(row["ee_pose"]) and len(record.ee_pose) == 6
        assert record.frames == row["frames"] and record.status == row["status"]
        assert record.result == row["result"] and record.arm == row["arm"]
        assert record.extra == {}     # every field the recorder writes has its place
    # A sparse row (an import, an older run) keeps the defaults; unknown fields go to extra.
    sparse = RecordedStep.from_row({"token": "MV_UP", "kind": "move", "ee_pose": [0] * 6,
                                    "gripper_width": 0.0, "frames": {}, "reasoning": None,
                                    "note": "x"})
    assert sparse.reasoning == "" and sparse.step is None and sparse.extra == {"note": "x"}


def test_metadata_is_read_and_updated_through_the_reader(recorded, tmp_path):
    import shutil

    from showharness_drake.data.episode_files import EpisodeError
    from showharness_drake.data.episodes import read_metadata
    from showharness_drake.data.recorder import update_metadata
    copy = tmp_path / "marked"
    shutil.copytree(recorded, copy)
    before = read_metadata(copy)
    assert before == read_episode(copy).metadata and before["status"] == "finished"
    after = update_metadata(copy, mark={"success": True, "by": "human"})
    assert read_episode(copy).metadata == after == dict(before, mark={"success": True, "by": "human"})
    assert list(after)[:len(before)] == list(before)   # the fields keep their order
    (copy / "metadata.json").write_text("[1, 2]")
    with pytest.raises(EpisodeError, match="metadata.json: not a JSON object"):
        update_metadata(copy, mark={"success": False})
    assert (copy / "metadata.json").read_text() == "[1, 2]"     # nothing written over it
