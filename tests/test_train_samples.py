"""Training samples from episode folders and from the sft JSONL layout:
every prompt rebuilt with agent.minimal_prompt."""

import json

import pytest

from showharness_drake.agent.minimal_prompt import minimal_messages
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.train.samples import DatasetError, load_dataset, split_by_episode
from ft_helpers import record_demos


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    return record_demos(load_scenario(DEFAULT_SCENARIO), tmp_path_factory.mktemp("demos"), [0, 2])


def test_every_executed_unit_is_a_sample_and_a_successful_episode_ends_with_done(demos):
    dataset = load_dataset([demos])
    episode = read_episode(demos / "seed0")
    mine = [s for s in dataset.samples if s.episode.endswith("seed0")]
    tokens = [row["token"] for row in episode.steps]
    # One sample per decision, then the terminal DONE on the final frames
    # (the oracle's episode ends on the monitor's success, without a DONE).
    assert [s.answer for s in mine] == tokens + ["DONE"]
    assert mine[0].recent == () and mine[3].recent == tuple(reversed(tokens[:3]))
    assert len(mine[10].recent) == 5 and mine[10].recent[0] == tokens[9]
    assert [p.parts[-2] for p in mine[4].images] == ["agentview", "wrist"]
    assert mine[-1].images[0].name == "final.png"
    assert mine[0].task == episode.instruction
    text = mine[3].messages(dataset.actions)[0]["content"][-1]["text"]
    assert f"Recent moves, newest first: {', '.join(mine[3].recent)}" in text
    ids = {e["id"] for e in dataset.manifest["sources"][0]["episodes"]}
    assert ids == {f"{demos.name}/seed0", f"{demos.name}/seed2"}
    assert all(len(e["sha256"]) == 64 for e in dataset.manifest["sources"][0]["episodes"])
    # Moves carry the demonstrator's step; the policy later moves by their median.
    moves = [(s, row) for s, row in zip(mine, episode.steps) if row["kind"] == "move"]
    assert moves and all(s.step_size == row["step_size"] for s, row in moves)
    assert all(s.step_size is None for s, row in zip(mine, episode.steps) if row["kind"] != "move")
    assert dataset.move_step in {row["step_size"] for _, row in moves}
    assert dataset.actions[:9] == ("MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP",
                                   "MV_DOWN", "GRASP", "RELEASE", "DONE")


def test_a_failed_episode_is_left_out_and_named_in_the_manifest(demos, tmp_path):
    import shutil
    copy = tmp_path / "copy"
    shutil.copytree(demos, copy)
    meta = read_metadata(copy / "seed2")
    meta["result"]["success"] = False
    (copy / "seed2" / "metadata.json").write_text(json.dumps(meta))
    dataset = load_dataset([copy])
    assert {s.episode for s in dataset.samples} == {"copy/seed0"}
    assert dataset.manifest["sources"][0]["skipped"] == [{"id": "seed2", "why": "success=False"}]
    assert len(load_dataset([copy], successful_only=False).samples) > len(dataset.samples)


def test_sft_jsonl_rows_give_the_same_samples_as_the_episode(demos, tmp_path):
    from_episodes = [s for s in load_dataset([demos]).samples if s.episode.endswith("seed0")]
    rows = []
    for s in from_episodes:
        rows.append(json.dumps({"messages": minimal_messages(s.task, list(s.recent), 2, answer=s.answer),
                                "images": [str(p) for p in s.images], "episode": "seed0"}))
    path = tmp_path / "sft.jsonl"
    path.write_text("\n".join(rows) + "\n")
    from_jsonl = load_dataset([path]).samples
    assert [(s.task, s.recent, s.images, s.answer) for s in from_jsonl] == \
        [(s.task, s.recent, s.images, s.answer) for s in from_episodes]


def test_the_dataset_exports_sft_file_trains_on_the_same_samples_and_actions(demos, tmp_path):
    from showharness_drake.data.episodes import find_episodes
    from showharness_drake.data.sft import export_sft
    out = demos.parent / f"{demos.name}_sft.jsonl"      # beside the data, as the docs advise
    if not out.exists():
        export_sft(find_episodes(demos), out, demos)
    from_export = load_dataset([out])
    from_episodes = load_dataset([demos])
    key = lambda s: (s.task, s.recent, tuple(p.resolve() for p in s.images), s.answer)
    assert sorted(map(key, from_export.samples)) == sorted(map(key, from_episodes.samples))
    assert from_export.actions == from_episodes.actions
    assert {s.episode for s in from_export.samples} == {"seed0", "seed2"}


def test_bad_data_is_one_clear_error_naming_the_place(tmp_path):
    with pytest.raises(DatasetError, match="not an episode folder tree or a .jsonl"):
        load_dataset([tmp_path / "nothing"])
    with pytest.raises(DatasetError, match="holds no episode folders"):
        load_dataset([tmp_path])
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"messages": [{"role": "user", "content": [{"type": "text", "text": "hi"}]}, '
                   '{"role": "assistant", "content": [{"type": "text", "text": "DONE"}]}], "images": []}\n')
    with pytest.raises(DatasetError, match="line 1: the user text is not a P_min prompt"):
        load_dataset([bad])
    bad.write_text("{not json\n")
    with pytest.raises(DatasetError, match="bad.jsonl line 1"):
        load_dataset([bad])


def test_held_out_episodes_are_whole(demos):
    samples = load_dataset([demos]).samples
    train, held = split_by_episode(samples, 0.5, seed=0)
    assert train and held
    assert not {s.episode for s in train} & {s.episode for s in held}
    assert len(train) + len(held) == len(samples)


def _record_with_cameras(root, keep, rename=None):
    """Oracle demonstrations in Drake with some of the cameras only (or one renamed)."""
    import copy
    import dataclasses
    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    scenario = load_scenario(DEFAULT_SCENARIO)
    cameras = [copy.copy(c) for c in scenario.cameras if c.name in keep]   # pydrake CameraConfig
    for camera in cameras:
        camera.name = rename or camera.name
    scenario = dataclasses.replace(scenario, cameras=cameras, reference_view=cameras[0].name)
    return record_demos(scenario, root, [1])


def test_samples_that_disagree_on_the_views_are_refused_naming_an_episode_of_each(demos, tmp_path):
    one_view = _record_with_cameras(tmp_path / "one_view", keep={"agentview"})
    assert load_dataset([one_view]).views == ("agentview",)         # alone, one view is fine
    assert load_dataset([demos]).views == ("agentview", "wrist")
    with pytest.raises(DatasetError) as caught:
        load_dataset([demos, one_view])
    message = str(caught.value)
    assert message.startswith("--data: the samples disagree on the camera views")
    assert f"episode {demos.name}/seed0 shows ['agentview', 'wrist']" in message
    assert "episode one_view/seed1 shows ['agentview']" in message
    # The same from the sft export of the one-view episode beside two-view folders.
    from showharness_drake.data.episodes import find_episodes
    from showharness_drake.data.sft import export_sft
    exported = tmp_path / "one_view_sft.jsonl"
    export_sft(find_episodes(one_view), exported, one_view)
    assert load_dataset([exported]).views == ("agentview",)
    with pytest.raises(DatasetError, match=r"disagree on the camera views .*episode seed1 shows \['agentview'\]"):
        load_dataset([demos, exported])


def test_a_dataset_without_any_image_is_refused(tmp_path):
    front_only = _record_with_cameras(tmp_path / "front", keep={"agentview"}, rename="front")
    with pytest.raises(DatasetError, match=r"none of the views \['agentview', 'wrist'\] was recorded "
                                           r"\(cameras: \['front'\]\)"):
        load_dataset([front_only])
    rows = tmp_path / "text_only.jsonl"           # P_min rows written without their views
    text_only = [{"messages": minimal_messages("Pick up the block.", [], 0, answer=answer), "images": [],
                  "episode": "e"} for answer in ("MV_FWD", "DONE")]
    rows.write_text("".join(json.dumps(row) + "\n" for row in text_only))
    with pytest.raises(DatasetError, match="no sample has an image; the model is prompted with the "
                                           "camera views"):
        load_dataset([rows])


def test_a_step_without_a_frame_of_a_recorded_view_is_one_error(demos, tmp_path):
    import shutil
    copy = tmp_path / demos.name
    shutil.copytree(demos, copy)
    steps = copy / "seed0" / "steps.jsonl"
    rows = [json.loads(line) for line in steps.read_text().splitlines()]
    del rows[4]["frames"]["wrist"]
    steps.write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.raises(DatasetError, match=r"seed0/steps.jsonl line 5: no frame of view 'wrist'"):
        load_dataset([copy])
