"""Dataset exports of recorded episode folders: LeRobot v3 (layout checked
here, lerobot itself in bench/check_lerobot_export.py), sft JSONL, the
original rollout layout both ways, `dataset collect` and `dataset stats`."""

import json
import shutil

import numpy as np
import pytest

from showharness_drake.agent.minimal_prompt import minimal_messages, recent_moves
from showharness_drake.agent.policies import OraclePolicy
from showharness_drake.cli import main
from showharness_drake.data.episodes import find_episodes, read_episode, read_metadata
from showharness_drake.eval.results import read_results
from showharness_drake.data.export import canonical_token, unit_vocabulary
from showharness_drake.episode import run_episode
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.protocol import EpisodeProtocol
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial

av = pytest.importorskip("av", reason='the dataset exports need pip install -e ".[data]"')
pd = pytest.importorskip("pandas")
pq = pytest.importorskip("pyarrow.parquet")


@pytest.fixture(scope="module")
def episodes_root(tmp_path_factory):
    """Two successful oracle episodes, stopped at success as `dataset collect`
    records them (no DONE row: the exports add the terminal sample), and one
    torn copy (a crash mid-row)."""
    root = tmp_path_factory.mktemp("data") / "sim_block"
    scenario = load_scenario(DEFAULT_SCENARIO)
    task = get_task("block_to_plate")
    for seed in (1, 2):
        result = run_episode(prepare_trial(scenario, task, seed=seed),
                             OraclePolicy.for_task(scenario.embodiment, task), root / f"seed{seed}",
                             protocol=EpisodeProtocol.STOP_ON_SUCCESS)
        assert result.success
    torn = root / "torn"
    shutil.copytree(root / "seed1", torn)
    lines = (torn / "steps.jsonl").read_text().splitlines(keepends=True)
    (torn / "steps.jsonl").write_text("".join(lines[:5]) + lines[5][:40])
    meta = read_metadata(torn)
    meta.update(status="interrupted", result={"success": False, "reason": "interrupted"})
    (torn / "metadata.json").write_text(json.dumps(meta))
    return root


def test_lerobot_layout_matches_the_episodes(episodes_root, tmp_path):
    out = tmp_path / "lr"
    assert main(["dataset", "export", str(episodes_root), "--format", "lerobot",
                 "--out", str(out), "--fps", "10"]) == 0
    episodes = find_episodes(episodes_root)
    steps = [s for e in episodes for s in e.steps]
    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10
    assert info["total_episodes"] == 3 and info["total_frames"] == len(steps)
    assert len(read_episode(episodes_root / "torn").steps) == 5
    features = info["features"]
    assert features["action"]["dtype"] == "int64" and features["action"]["shape"] == [1]
    assert features["action"]["names"] == unit_vocabulary()
    joints = len(steps[0]["joint_positions"])
    assert features["observation.state"]["shape"] == [7 + joints]

    data = pq.read_table(out / "data/chunk-000/file-000.parquet").to_pandas()
    assert len(data) == info["total_frames"]
    assert list(data["index"]) == list(range(len(data)))
    names = features["action"]["names"]
    assert [names[a] for a in data["action"]] == [canonical_token(s["token"]) for s in steps]
    assert list(data["action.token"]) == [s["token"] for s in steps]
    row, step = data.iloc[7], steps[7]
    np.testing.assert_allclose(row["observation.state"],
                               [*step["ee_pose"], step["gripper_width"], *step["joint_positions"]],
                               rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(row["action.ee_target"], step["ee_target"], atol=1e-6)
    assert row["action.step_size"] == pytest.approx(step["step_size"])

    # The tasks table keeps its index (the task text): without the pandas index
    # metadata LeRobot would read task names as numbers.
    tasks = pd.read_parquet(out / "meta/tasks.parquet")
    assert tasks.index.name == "task"
    assert list(tasks.index) == ["Pick up the red block and put it on the plate."]
    assert tasks.loc[tasks.index[0], "task_index"] == 0

    meta = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pandas()
    assert list(meta["length"]) == [len(e.steps) for e in episodes]
    assert list(meta["dataset_to_index"] - meta["dataset_from_index"]) == list(meta["length"])
    assert list(meta["truncated"]) == [not e.complete for e in episodes]
    assert list(meta["tasks"].map(list)) == [[e.instruction] for e in episodes]

    stats = json.loads((out / "meta/stats.json").read_text())
    assert stats["observation.state"]["count"] == [len(steps)]
    assert np.array(stats["observation.images.wrist"]["mean"]).shape == (3, 1, 1)

    # Each camera's video holds every frame, in order, timed frame_index / fps
    # from the episode's from_timestamp.
    for view in ("agentview", "wrist"):
        key = f"observation.images.{view}"
        with av.open(str(out / f"videos/{key}/chunk-000/file-000.mp4")) as container:
            frames = [(float(f.time), f.to_ndarray(format="rgb24"))
                      for f in container.decode(video=0)]
        assert len(frames) == len(steps)
        second = episodes[1]
        start = meta.iloc[1][f"videos/{key}/from_timestamp"]
        k = int(meta.iloc[1]["dataset_from_index"]) + 3
        assert frames[k][0] == pytest.approx(start + 3 / 10)
        png = second.frame(3, view).astype(int)
        assert np.abs(frames[k][1].astype(int) - png).mean() < 4.0
        assert np.abs(frames[k + 1][1].astype(int) - png).mean() > np.abs(
            frames[k][1].astype(int) - png).mean()


def test_sft_rows_are_the_prompts_the_policy_sees(episodes_root, tmp_path):
    out = tmp_path / "sft" / "samples.jsonl"
    assert main(["dataset", "export", str(episodes_root), "--format", "sft", "--out", str(out)]) == 0
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    episodes = find_episodes(episodes_root)
    successful = [e for e in episodes if e.success]
    assert len(rows) == sum(len(e.steps) for e in episodes) + len(successful)
    actions = tuple(rows[0]["actions"])
    assert actions[:9] == ("MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP", "MV_DOWN",
                           "GRASP", "RELEASE", "DONE")
    used = {t for e in episodes for t in e.tokens}
    assert set(actions) >= used
    seed2 = read_episode(episodes_root / "seed2")
    mine = [r for r in rows if r["episode"] == "seed2"]
    assert [r["answer"] for r in mine] == seed2.tokens + ["DONE"]
    r = mine[8]
    recent = recent_moves(seed2.tokens[:8])
    assert r["recent"] == recent and len(recent) == 5 and recent[0] == seed2.tokens[7]
    assert r["messages"] == minimal_messages(seed2.instruction, recent, num_images=2,
                                             actions=actions, answer=seed2.tokens[8])
    assert r["conversations"][0]["content"].startswith("<image><image>")
    assert r["conversations"][1] == {"role": "assistant", "content": seed2.tokens[8]}
    images = [(out.parent / p).resolve() for p in r["images"]]
    assert images == [seed2.frame_path(8, "agentview").resolve(),
                      seed2.frame_path(8, "wrist").resolve()]
    done = mine[-1]
    assert done["terminal"] and done["answer"] == "DONE" and done["step"] == len(seed2.tokens)
    assert done["images"][0].endswith("frames/agentview/final.png")
    assert done["recent"] == recent_moves(seed2.tokens)
    torn = [r for r in rows if r["episode"] == "torn"]
    assert len(torn) == 5 and not any(r["complete"] for r in torn)
    assert not any(r["terminal"] for r in torn)


def test_rollouts_round_trip(episodes_root, tmp_path):
    rollouts, imported = tmp_path / "rollouts", tmp_path / "imported"
    source = tmp_path / "only_seed1"
    shutil.copytree(episodes_root / "seed1", source / "seed1")
    assert main(["dataset", "export", str(source), "--format", "showharness-rollouts",
                 "--out", str(rollouts)]) == 0
    rows = [json.loads(l) for l in (rollouts / "rollout_000/actions.jsonl").read_text().splitlines()]
    original = read_episode(source / "seed1")
    assert set(rows[0]) == {"step", "token", "kind", "gripper_closed", "ee_pose", "gripper_width",
                            "agentview", "wrist", "time"}
    assert [r["token"] for r in rows] == original.tokens
    grasp = original.tokens.index("GRASP")
    assert not rows[grasp]["gripper_closed"] and rows[grasp + 1]["gripper_closed"]
    assert (rollouts / "rollout_000" / rows[3]["wrist"]).is_file()

    assert main(["dataset", "import", str(rollouts), "--from", "showharness-rollouts",
                 "--out", str(imported)]) == 0
    back = read_episode(imported / "rollout_000")
    assert back.tokens == original.tokens and back.instruction == original.instruction
    assert back.complete and back.success
    assert [s["ee_pose"] for s in back.steps] == [s["ee_pose"] for s in original.steps]
    np.testing.assert_array_equal(back.frame(4, "wrist"), original.frame(4, "wrist"))


def test_bad_input_names_the_folder_and_leaves_nothing(episodes_root, tmp_path, capsys):
    not_episode = tmp_path / "empty"
    not_episode.mkdir()
    assert main(["dataset", "export", str(not_episode), "--format", "sft",
                 "--out", str(tmp_path / "x.jsonl")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and str(not_episode) in err and err.count("\n") == 1

    existing = tmp_path / "exists"
    existing.mkdir()
    assert main(["dataset", "export", str(episodes_root), "--format", "lerobot",
                 "--out", str(existing)]) == 2
    assert "already exists" in capsys.readouterr().err

    # A frame that cannot be read halfway through: the export fails, and no
    # half-written dataset (nor its temporary folder) is left behind.
    broken = tmp_path / "broken"
    shutil.copytree(episodes_root / "seed1", broken / "a")
    shutil.copytree(episodes_root / "seed2", broken / "b")
    (broken / "b/frames/wrist/0004.png").write_bytes(b"not a png")
    out = tmp_path / "out" / "lr"
    assert main(["dataset", "export", str(broken), "--format", "lerobot", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1
    assert f"{broken / 'b'}/steps.jsonl line 5: frames.wrist" in err and "0004.png" in err
    assert not out.exists() and list((tmp_path / "out").iterdir()) == []


def test_import_rejects_an_unknown_token(tmp_path, capsys):
    rollout = tmp_path / "r" / "rollout_000"
    (rollout / "agentview").mkdir(parents=True)
    (rollout / "actions.jsonl").write_text(json.dumps(
        {"step": 0, "token": "JUMP", "kind": "move", "ee_pose": [0] * 6, "gripper_width": 0.08,
         "agentview": "agentview/0000.png"}) + "\n")
    assert main(["dataset", "import", str(tmp_path / "r"), "--from", "showharness-rollouts",
                 "--out", str(tmp_path / "imp")]) == 2
    err = capsys.readouterr().err
    assert "JUMP" in err and "actions.jsonl" in err and not (tmp_path / "imp").exists()


def test_collect_keeps_successes_and_resumes(tmp_path, capsys):
    out = tmp_path / "collected"
    argv = ["dataset", "collect", "--task", "block_to_plate", "--policy", "oracle",
            "--episodes", "2", "--out", str(out)]
    assert main(argv) == 0
    episodes = find_episodes(out)
    assert len(episodes) == 2 and all(e.success and e.complete for e in episodes)
    assert len({e.metadata["seed"] for e in episodes}) == 2
    captured = capsys.readouterr()
    assert "2 episodes (2 run now, 0 earlier" in captured.out
    # The progress lines speak of collecting episodes, not of an eval's trials.
    assert "collect 2/2 episodes  block_to_plate [default]  oracle  success in " in captured.err
    assert "eval" not in captured.err
    assert main(argv) == 0                               # resumed: nothing to run again
    assert "(0 run now, 2 earlier" in capsys.readouterr().out

    failing = tmp_path / "failing"
    assert main(["dataset", "collect", "--policy", "scripted:MV_UP,DONE", "--episodes", "1",
                 "--out", str(failing)]) == 0
    assert "0 episode folders" in capsys.readouterr().out
    rows = read_results(failing / "results.jsonl")
    assert len(rows) == 1 and not rows[0]["success"]
    assert not (failing / rows[0]["episode"]).exists()


def test_stats(episodes_root, capsys):
    assert main(["dataset", "stats", str(episodes_root), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["episodes"] == 3 and stats["successes"] == 2
    assert stats["incomplete"] == [str(episodes_root / "torn")]
    assert stats["sources"] == {"oracle": stats["steps"]}
    assert sum(stats["units"].values()) == stats["steps"]
