"""The dense record (--record-rate: the measured trajectory and every view at
a fixed rate, data/dense.py) and the continuous-action LeRobot export built
on it (--action ee_pose|ee_delta|joint, data/lerobot_continuous.py); the
real lerobot reads it in bench/check_lerobot_export.py."""

import json
import shutil

import numpy as np
import pytest

from showharness_drake.agent.policies import OraclePolicy, ScriptedPolicy
from showharness_drake.agent.policies.independent import IndependentArms
from showharness_drake.cli import main
from showharness_drake.data.episodes import read_episode
from showharness_drake.data.lerobot_continuous import rotation_matrix, rotation_vector
from showharness_drake.episode import run_episode
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.protocol import EpisodeProtocol
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial

pd = pytest.importorskip("pandas", reason='the LeRobot export needs pip install -e ".[data]"')
pytest.importorskip("pyarrow")


@pytest.fixture(scope="module")
def dense_episode(tmp_path_factory):
    """An oracle block_to_plate episode recorded with the dense record at 10 Hz."""
    out = tmp_path_factory.mktemp("dense") / "oracle"
    scenario = load_scenario(DEFAULT_SCENARIO)
    task = get_task("block_to_plate")
    result = run_episode(prepare_trial(scenario, task, seed=1),
                         OraclePolicy.for_task(scenario.embodiment, task), out,
                         protocol=EpisodeProtocol.STOP_ON_SUCCESS, record_rate=10)
    assert result.success
    return out


def export(source, out, action, *extra):
    assert main(["dataset", "export", str(source), "--format", "lerobot", "--action", action,
                 "--out", str(out), *extra]) == 0
    info = json.loads((out / "meta" / "info.json").read_text())
    frame = pd.read_parquet(out / "data" / "chunk-000" / "file-000.parquet")
    return info, frame, np.stack(frame["observation.state"]), np.stack(frame["action"])


def ticks_of(episode, step):
    return [i for i, s in enumerate(episode.samples[:-1]) if s.step == step]


@pytest.mark.slow
def test_the_dense_record_samples_the_episode_at_its_rate(dense_episode):
    episode = read_episode(dense_episode)
    samples = episode.samples
    assert episode.metadata["record_rate"] == 10 and not episode.dense_truncated
    times = np.array([s.time for s in samples])
    assert times[0] == 0 and np.allclose(np.diff(times), 0.1)
    # It covers the episode: the last sample is within a tick of its end.
    assert episode.metadata["result"]["sim_time"] - times[-1] < 0.1 + 1e-9
    # Every executed unit has samples tagged with it, in order.
    assert [s.step for s in samples] == sorted(s.step for s in samples)
    assert {s.step for s in samples} == {row["step"] for row in episode.steps}
    # The sample at a decision's instant measures what the step row measured then.
    rows = {round(row["time"], 6): row for row in episode.steps}
    matched = [(s, rows[round(s.time, 6)]) for s in samples if round(s.time, 6) in rows]
    assert len(matched) >= 3
    for sample, row in matched:
        arm = sample.arms["franka"]
        assert np.allclose(arm.ee_pose, row["ee_pose"], atol=1e-9)
        assert np.allclose(arm.joint_positions, row["joint_positions"], atol=1e-9)
        assert arm.gripper_width == pytest.approx(row["gripper_width"], abs=1e-9)
    # Every view, at every stamp; the first is the episode's first frame.
    assert episode.sample_frame(samples[0], "wrist").shape == episode.frame(0, "wrist").shape
    assert np.array_equal(episode.sample_frame(samples[0], "agentview"),
                          episode.frame(0, "agentview"))
    assert len(list((dense_episode / "dense" / "wrist").iterdir())) == len(samples)


@pytest.mark.slow
def test_each_continuous_action_is_the_recorded_motion(dense_episode, tmp_path):
    episode = read_episode(dense_episode)
    samples = episode.samples
    poses = np.array([s.arms["franka"].ee_pose for s in samples])
    widths = np.array([s.arms["franka"].gripper_width for s in samples])
    n = len(samples) - 1

    info, frame, state, action = export(dense_episode, tmp_path / "delta", "ee_delta")
    assert info["fps"] == 10 and info["total_frames"] == n == len(frame)
    assert info["features"]["action"]["names"] == ["dx", "dy", "dz", "drx", "dry", "drz",
                                                   "gripper_width"]
    assert np.allclose(frame["timestamp"], np.arange(n) / 10, atol=1e-6)
    assert np.allclose(frame["sim_time"], [s.time for s in samples[:-1]], atol=1e-5)
    # The deltas add up to the whole motion, and to each unit's.
    assert np.allclose(action[:, :3].sum(0), poses[-1, :3] - poses[0, :3], atol=1e-4)
    step_size = {row["step"]: row["step_size"] for row in episode.steps}
    tokens = {row["step"]: row["token"] for row in episode.steps}
    up = [k for k, t in tokens.items() if t == "MV_UP"][0]
    dz = action[ticks_of(episode, up)].sum(0)
    assert len(ticks_of(episode, up)) >= 2          # spread over its ticks
    assert 0.75 * step_size[up] < dz[2] < 1.25 * step_size[up]
    assert abs(dz[0]) < 0.3 * step_size[up] and abs(dz[1]) < 0.3 * step_size[up]
    # A rotation unit turns about the vertical: drz carries it, by the unit's degrees.
    turn = [k for k, t in tokens.items() if t.startswith("ROTATE")][0]
    spin = action[ticks_of(episode, turn), 3:6].sum(0)
    assert abs(np.degrees(spin[2])) == pytest.approx(step_size[turn], rel=0.25)
    assert np.abs(spin[:2]).max() < 0.05
    # The width is continuous and falls while GRASP closes the fingers: the
    # ticks that see it close are those from the GRASP decision to its end.
    grasp = [row for row in episode.steps if row["token"] == "GRASP"][0]
    closing = np.flatnonzero(action[:, 6] < state[:, 6] - 0.002)
    assert len(closing) >= 1
    assert state[closing[0], 6] - action[closing[-1], 6] == pytest.approx(
        grasp["gripper_width"] - grasp["gripper_width_after"], abs=0.003)
    assert grasp["gripper_width"] - grasp["gripper_width_after"] > 0.02
    assert all(grasp["time"] - 0.1 - 1e-6 <= frame["sim_time"][k]
               <= grasp["time"] + grasp["settle_time"] for k in closing)
    assert np.allclose(action[:, 6], widths[1:], atol=1e-6)

    info, frame, state, action = export(dense_episode, tmp_path / "pose", "ee_pose")
    assert info["features"]["action"]["names"] == ["x", "y", "z", "roll", "pitch", "yaw",
                                                   "gripper_width"]
    assert np.allclose(action[:-1], state[1:], atol=1e-6)        # the next tick's state
    assert np.allclose(state[:, :3], poses[:-1, :3], atol=1e-6)
    # The angles name the recorded rotations, unwrapped: the tool points
    # down (roll near +-pi) and its roll never jumps a turn between ticks.
    assert np.abs(np.diff(state[:, 3:6], axis=0)).max() < 0.5
    for k in (0, n // 2, n - 1):
        assert np.allclose(rotation_matrix(state[k, 3:6]), rotation_matrix(poses[k, 3:]),
                           atol=1e-5)

    info, frame, state, action = export(dense_episode, tmp_path / "joint", "joint")
    joints = np.array([s.arms["franka"].joint_positions for s in samples])
    assert info["features"]["action"]["names"][-1] == "gripper_width"
    assert action.shape == (n, joints.shape[1] + 1)
    assert np.allclose(action[:, :-1], joints[1:], atol=1e-6)
    assert np.allclose(state[:, :-1], joints[:-1], atol=1e-6)

    # A slower rate picks every other sample; a faster one than recorded is refused.
    info, frame, state, action = export(dense_episode, tmp_path / "slow", "ee_pose", "--rate", "5")
    assert info["fps"] == 5 and np.allclose(frame["sim_time"], [s.time for s in samples[:-1:2]][
        :len(frame)], atol=1e-5)


@pytest.mark.slow
def test_a_damaged_or_missing_dense_record_is_named(dense_episode, tmp_path, capsys):
    assert main(["dataset", "export", str(dense_episode), "--format", "lerobot", "--action",
                 "ee_pose", "--rate", "20", "--out", str(tmp_path / "fast")]) == 2
    assert "fewer than --rate 20" in capsys.readouterr().err
    assert not (tmp_path / "fast").exists()

    torn = tmp_path / "torn"
    shutil.copytree(dense_episode, torn)
    lines = (torn / "dense.jsonl").read_text().splitlines(keepends=True)
    (torn / "dense.jsonl").write_text("".join(lines[:20]) + lines[20][:50])
    info, frame, _, _ = export(torn, tmp_path / "torn_out", "ee_delta")
    assert info["total_frames"] == 19
    assert "dense.jsonl ends in a half-written row; its 20 whole samples" in capsys.readouterr().err
    episodes = pd.read_parquet(tmp_path / "torn_out" / "meta" / "episodes" / "chunk-000" /
                               "file-000.parquet")
    assert episodes["truncated"].tolist() == [True]

    (torn / "dense.jsonl").write_text("".join(lines[:5]) + "{not json\n" + "".join(lines[6:]))
    assert main(["dataset", "export", str(torn), "--format", "lerobot", "--action", "joint",
                 "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and f"{torn}/dense.jsonl line 6 is not valid JSON" in err
    row = json.loads(lines[5])
    row["arms"]["franka"]["ee_pose"] = row["arms"]["franka"]["ee_pose"][:4]
    (torn / "dense.jsonl").write_text("".join(lines[:5]) + json.dumps(row) + "\n")
    assert main(["dataset", "export", str(torn), "--format", "lerobot", "--action", "joint",
                 "--out", str(tmp_path / "bad")]) == 2
    assert "dense.jsonl line 6: arms.franka.ee_pose has 4 numbers, not 6" in capsys.readouterr().err
    (torn / "dense.jsonl").write_text("".join(lines[:8]))
    (torn / "dense" / "wrist" / "000003.png").unlink()
    assert main(["dataset", "export", str(torn), "--format", "lerobot", "--action", "joint",
                 "--out", str(tmp_path / "bad")]) == 2
    assert "sample 3: frames.wrist" in capsys.readouterr().err
    (torn / "dense.jsonl").unlink()
    assert main(["dataset", "export", str(torn), "--format", "lerobot", "--action", "joint",
                 "--out", str(tmp_path / "bad")]) == 2
    assert "has no dense record (dense.jsonl); record the episodes with --record-rate" in (
        capsys.readouterr().err)
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_sim_records_the_dense_record_only_when_asked(tmp_path, capsys):
    argv = ["sim", "--policy", "scripted", "--tokens", "MV_UP@coarse", "DONE"]
    assert main([*argv, "--out", str(tmp_path / "plain")]) == 1       # ran; the task failed
    assert not (tmp_path / "plain" / "dense.jsonl").exists()
    assert not (tmp_path / "plain" / "dense").exists()
    assert "record_rate" not in read_episode(tmp_path / "plain").metadata
    assert main([*argv, "--record-rate", "20", "--out", str(tmp_path / "dense")]) == 1
    episode = read_episode(tmp_path / "dense")
    assert episode.metadata["record_rate"] == 20
    assert np.allclose(np.diff([s.time for s in episode.samples]), 0.05)
    # The unit export of a dense episode is the unit export it always was.
    assert main(["dataset", "export", str(tmp_path / "dense"), "--format", "lerobot",
                 "--out", str(tmp_path / "units")]) == 0
    info = json.loads((tmp_path / "units" / "meta" / "info.json").read_text())
    assert info["total_frames"] == 2 and info["features"]["action"]["dtype"] == "int64"


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "fast", "1000"])
def test_a_bad_record_rate_is_one_error(value, tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["sim", "--record-rate", value, "--out", str(tmp_path / "x")])
    assert stop.value.code == 2
    assert "--record-rate" in capsys.readouterr().err and not (tmp_path / "x").exists()


@pytest.mark.parametrize("argv, message", [
    (["--format", "sft", "--action", "ee_pose"], "--action ee_pose is for --format lerobot"),
    (["--format", "lerobot", "--rate", "10"], "--rate is the continuous actions' tick rate"),
    (["--format", "lerobot", "--action", "joint", "--rate", "0"], "--rate must be at least 1"),
])
def test_bad_export_options_are_one_error(argv, message, tmp_path, capsys):
    assert main(["dataset", "export", str(tmp_path), *argv, "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.startswith(f"error: {message}")
    assert not (tmp_path / "o").exists()


def test_rotation_vectors_match_drake():
    from pydrake.common.eigen_geometry import AngleAxis
    from pydrake.math import RollPitchYaw, RotationMatrix
    rng = np.random.default_rng(3)
    for _ in range(200):
        rpy = rng.uniform(-np.pi, np.pi, 3) * [1, 0.5, 1]
        R = RotationMatrix(RollPitchYaw(rpy)).matrix()
        assert np.allclose(rotation_matrix(rpy), R, atol=1e-12)
        angle_axis = RotationMatrix(R).ToAngleAxis()
        assert np.allclose(rotation_vector(R), angle_axis.axis() * angle_axis.angle(), atol=1e-9)
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    for angle in (0.0, 1e-9, 3.0, np.pi - 1e-9):
        R = RotationMatrix(AngleAxis(angle, axis)).matrix()
        assert np.allclose(rotation_vector(R), axis * angle, atol=1e-7)


@pytest.mark.slow
def test_a_two_arm_rig_exports_both_arms_by_name(tmp_path):
    rig = load_scenario("agilex_dual_sim")
    policy = IndependentArms({"left": ScriptedPolicy(["MV_UP@coarse", "DONE"]),
                              "right": ScriptedPolicy(["GRASP", "DONE"])})
    out = tmp_path / "rig"
    run_episode(prepare_trial(rig, get_task("tidy_the_table")), policy, out, record_rate=10)
    info, frame, state, action = export(out, tmp_path / "delta", "ee_delta")
    names = info["features"]["action"]["names"]
    assert names[:7] == [f"left.{n}" for n in ("dx", "dy", "dz", "drx", "dry", "drz",
                                                "gripper_width")]
    assert names[7:] == [f"right.{n}" for n in ("dx", "dy", "dz", "drx", "dry", "drz",
                                                 "gripper_width")]
    assert info["features"]["observation.state"]["names"][7] == "right.x"
    step = rig.arms[0].embodiment.coarse_step
    assert action[:, 2].sum() == pytest.approx(step, rel=0.25)      # left rose
    assert abs(action[:, 9].sum()) < 0.005                           # right stayed
    assert action[-1, 13] < state[0, 13] - 0.005                     # right closed
    assert action[-1, 6] == pytest.approx(state[0, 6], abs=1e-3)     # left stayed open
