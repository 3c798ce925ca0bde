"""Episode folders are input: every path they name stays inside the folder,
and a damaged file is one error naming the episode, the file and the line,
in every export, `dataset stats` and the training sample builder (the
reader, data/episodes.py + data/episode_files.py, is where it is checked)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from showharness_drake.agent.policies import ScriptedPolicy
from showharness_drake.cli import main
from showharness_drake.data.episodes import EpisodeError, find_episodes, read_episode
from showharness_drake.episode import run_episode
from showharness_drake.tasks import get_task
from showharness_drake.train.samples import DatasetError, load_dataset
from showharness_drake.tasks.trial import prepare_trial

pytest.importorskip("av", reason='the dataset exports need pip install -e ".[data]"')
pytest.importorskip("pyarrow.parquet")

EXPORTS = ("lerobot", "sft", "showharness-rollouts")
CONSUMERS = (*EXPORTS, "train")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One real episode (3 steps, both views), marked successful by a person
    so that the sft export and the trainer use it, DONE row included."""
    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    out = tmp_path_factory.mktemp("ep") / "one"
    run_episode(prepare_trial(load_scenario(DEFAULT_SCENARIO), get_task("block_to_plate")),
                ScriptedPolicy(["MV_UP", "MV_LEFT@coarse"]), out)
    meta = json.loads((out / "metadata.json").read_text())
    meta["mark"] = {"success": True, "by": "human"}
    (out / "metadata.json").write_text(json.dumps(meta))
    return out


def copy_of(recorded, tmp_path) -> Path:
    """A dataset tree `data/ep` holding a copy of the episode, and a PNG
    outside it (`outside/secret.png`, also `outside/wrist/*`) to point at."""
    episode = tmp_path / "data" / "ep"
    shutil.copytree(recorded, episode)
    shutil.copytree(recorded / "frames" / "wrist", tmp_path / "outside" / "wrist")
    shutil.copy(recorded / "frames" / "agentview" / "0001.png", tmp_path / "outside" / "secret.png")
    return episode


def edit_rows(episode: Path, change) -> None:
    lines = (episode / "steps.jsonl").read_text().splitlines()
    rows = [json.loads(line) for line in lines]
    change(rows)
    (episode / "steps.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def consume(consumer: str, episode: Path, tmp_path: Path, capsys) -> tuple[int, str, Path]:
    """Run one consumer on the tree holding `episode`: (exit status, its one
    message, the output path that must not exist after a refusal, if any)."""
    root = episode.parent
    if consumer == "train":
        try:
            load_dataset([root])
        except DatasetError as e:
            return 2, f"error: {e}\n", None
        return 0, "", None
    out = tmp_path / "exported" / ("out.jsonl" if consumer == "sft" else "out")
    status = main(["dataset", "export", str(root), "--format", consumer, "--out", str(out)])
    return status, capsys.readouterr().err, out


def assert_refused(result, *expected: str) -> None:
    status, err, out = result
    assert status == 2, err
    assert err.startswith("error:") and err.count("\n") == 1, err
    for text in expected:
        assert text in err, (text, err)
    if out is not None:
        assert not out.exists()
        if out.parent.exists():              # nor a temporary folder beside it
            assert list(out.parent.iterdir()) == []


# -- 1. paths stay inside the episode folder -------------------------------------------------

def _absolute(episode, tmp_path):
    edit_rows(episode, lambda rows: rows[1]["frames"].update(wrist=str(tmp_path / "outside/secret.png")))
    return "line 2: frames.wrist", "is absolute"


def _dotdot(episode, tmp_path):
    edit_rows(episode, lambda rows: rows[1]["frames"].update(wrist="../../outside/secret.png"))
    return "line 2: frames.wrist", "'..'"


def _dotdot_back_inside(episode, tmp_path):
    # Even a `..` that would land inside again: the recorder never writes one.
    edit_rows(episode, lambda rows: rows[1]["frames"].update(wrist="frames/../frames/wrist/0001.png"))
    return "line 2: frames.wrist", "'..'"


def _symlinked_frame(episode, tmp_path):
    frame = episode / "frames/wrist/0001.png"
    frame.unlink()
    frame.symlink_to(tmp_path / "outside/secret.png")
    return "line 2: frames.wrist", "symlink"


def _symlinked_subfolder(episode, tmp_path):
    shutil.rmtree(episode / "frames/wrist")
    (episode / "frames/wrist").symlink_to(tmp_path / "outside/wrist", target_is_directory=True)
    return "line 1: frames.wrist", "symlink"


def _nul_byte(episode, tmp_path):
    edit_rows(episode, lambda rows: rows[1]["frames"].update(wrist="frames/wrist/0001.png\x00.txt"))
    return "line 2: frames.wrist", "control character"


def _newline(episode, tmp_path):
    edit_rows(episode, lambda rows: rows[1]["frames"].update(wrist="frames/wrist/\n0001.png"))
    return "line 2: frames.wrist", "control character"


def _not_utf8(episode, tmp_path):
    edit_rows(episode, lambda rows: rows[1]["frames"].update(wrist="frames/wrist/\udcff.png"))
    return "line 2: frames.wrist", "not UTF-8"


def _symlinked_metadata(episode, tmp_path):
    shutil.copy(episode / "metadata.json", tmp_path / "outside/metadata.json")
    (episode / "metadata.json").unlink()
    (episode / "metadata.json").symlink_to(tmp_path / "outside/metadata.json")
    return "metadata.json", "symlink"


ESCAPES = [_absolute, _dotdot, _dotdot_back_inside, _symlinked_frame, _symlinked_subfolder,
           _nul_byte, _newline, _not_utf8, _symlinked_metadata]


@pytest.mark.parametrize("consumer", CONSUMERS)
@pytest.mark.parametrize("escape", ESCAPES, ids=lambda f: f.__name__.strip("_"))
def test_a_path_out_of_the_episode_is_refused_everywhere(recorded, tmp_path, capsys, consumer, escape):
    episode = copy_of(recorded, tmp_path)
    where, why = escape(episode, tmp_path)
    assert_refused(consume(consumer, episode, tmp_path, capsys), str(episode), where, why)


@pytest.mark.parametrize("consumer", ("sft", "train"))
def test_a_symlinked_final_frame_is_refused(recorded, tmp_path, capsys, consumer):
    episode = copy_of(recorded, tmp_path)
    edit_rows(episode, lambda rows: rows.pop())   # no DONE unit: the final frames are a sample
    final = episode / "frames/wrist/final.png"
    final.unlink()
    final.symlink_to(tmp_path / "outside/secret.png")
    assert_refused(consume(consumer, episode, tmp_path, capsys),
                   f"{episode}/frames/wrist/final.png", "symlink")


def test_a_symlink_that_stays_inside_is_read(recorded, tmp_path, capsys):
    episode = copy_of(recorded, tmp_path)
    frame = episode / "frames/wrist/0001.png"
    frame.unlink()
    frame.symlink_to("0000.png")
    assert read_episode(episode).frame_path(1, "wrist") == (episode / "frames/wrist/0000.png").resolve()
    assert consume("showharness-rollouts", episode, tmp_path, capsys)[0] == 0


def test_the_rollouts_export_does_not_copy_etc_passwd(recorded, tmp_path):
    """The probe's case, through the real CLI."""
    episode = copy_of(recorded, tmp_path)
    edit_rows(episode, lambda rows: rows[0]["frames"].update(agentview="/etc/passwd"))
    out = tmp_path / "rollouts"
    done = subprocess.run([sys.executable, "-m", "showharness_drake.cli", "dataset", "export",
                           str(episode.parent), "--format", "showharness-rollouts", "--out", str(out)],
                          capture_output=True, text=True, timeout=300, env=os.environ)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.startswith("error:") and done.stderr.count("\n") == 1
    assert f"{episode}/steps.jsonl line 1: frames.agentview: the path '/etc/passwd' is absolute" in done.stderr
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["data", "outside"]


def test_an_import_keeps_frame_paths_inside_the_rollout(recorded, tmp_path, capsys):
    rollouts = tmp_path / "rollouts"
    assert main(["dataset", "export", str(recorded), "--format", "showharness-rollouts",
                 "--out", str(rollouts)]) == 0
    capsys.readouterr()
    actions = rollouts / "rollout_000" / "actions.jsonl"
    rows = [json.loads(line) for line in actions.read_text().splitlines()]
    for bad, why in (("/etc/passwd", "is absolute"), ("../../x.png", "'..'"),
                     ("wrist/\x00.png", "control character")):
        rows[1]["wrist"] = bad
        actions.write_text("".join(json.dumps(r) + "\n" for r in rows))
        out = tmp_path / "imported"
        assert main(["dataset", "import", str(rollouts), "--from", "showharness-rollouts",
                     "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{actions} line 2: wrist" in err and why in err, err
        assert not out.exists()


# -- 2. an episode without cameras would train text-only -------------------------------------

@pytest.mark.parametrize("consumer", CONSUMERS)
@pytest.mark.parametrize("cameras", ["missing", "empty"])
def test_an_episode_without_cameras_is_named_not_exported_without_images(
        recorded, tmp_path, capsys, consumer, cameras):
    episode = copy_of(recorded, tmp_path)
    meta = json.loads((episode / "metadata.json").read_text())
    if cameras == "missing":
        del meta["cameras"]
    else:
        meta["cameras"] = []
    (episode / "metadata.json").write_text(json.dumps(meta))
    assert_refused(consume(consumer, episode, tmp_path, capsys), str(episode), "cameras")


# -- 3. damaged files: one error naming the episode and the line -----------------------------

def _row(index, **fields):
    def change(rows):
        rows[index].update(fields)
    return change


DAMAGED_ROWS = {
    "token_not_a_string": (_row(1, token=5), "line 2: token is 5"),
    "unknown_unit": (_row(1, token="JUMP"), "line 2:"),
    "ee_pose_a_string": (_row(0, ee_pose="abc"), "line 1: ee_pose"),
    "ee_pose_too_short": (_row(2, ee_pose=[0.1, 0.2]), "line 3: ee_pose"),
    "gripper_width_text": (_row(1, gripper_width="wide"), "line 2: gripper_width"),
    "frames_a_list": (_row(1, frames=["frames/wrist/0001.png"]), "line 2: frames"),
    "frame_path_a_number": (_row(1, frames={"agentview": 3, "wrist": 4}), "line 2: frames"),
    "step_size_text": (_row(1, step_size="big"), "line 2: step_size"),
    "info_a_string": (_row(1, info="human"), "line 2: info"),
    "source_a_number": (_row(1, info={"source": 7}), "line 2: info.source"),
    "joints_text": (_row(1, joint_positions=["a"]), "line 2: joint_positions"),
    "no_token": (lambda rows: rows[1].pop("token"), "line 2: no field 'token'"),
}


@pytest.mark.parametrize("case", sorted(DAMAGED_ROWS))
def test_a_row_of_the_wrong_type_names_its_line(recorded, tmp_path, case):
    episode = copy_of(recorded, tmp_path)
    change, where = DAMAGED_ROWS[case]
    edit_rows(episode, change)
    with pytest.raises(EpisodeError) as raised:
        read_episode(episode)
    assert f"{episode}/steps.jsonl {where}" in str(raised.value)


def _write(name, data: bytes):
    def damage(episode):
        (episode / name).write_bytes(data)
    return damage


def _middle_row(data: bytes):
    def damage(episode):
        lines = (episode / "steps.jsonl").read_bytes().splitlines(keepends=True)
        (episode / "steps.jsonl").write_bytes(lines[0] + data + b"\n" + b"".join(lines[2:]))
    return damage


def _remove(name):
    def damage(episode):
        (episode / name).unlink()
    return damage


DAMAGED_FILES = {
    "row_not_json": (_middle_row(b'{"token": "MV_UP", '), "steps.jsonl line 2 is not valid JSON"),
    "row_not_utf8": (_middle_row(b'{"token": "\xff\xfe"}'), "steps.jsonl line 2 is not valid JSON"),
    "row_an_array": (_middle_row(b"[1, 2]"), "steps.jsonl line 2: a row is a JSON object, not list"),
    "metadata_broken": (_write("metadata.json", b'{"task": '), "metadata.json is not valid JSON"),
    "metadata_empty": (_write("metadata.json", b""), "metadata.json is not valid JSON"),
    "metadata_binary": (_write("metadata.json", b"\x89PNG\xff\x00"), "metadata.json is not valid JSON"),
    "metadata_a_list": (_write("metadata.json", b"[]"), "metadata.json: not a JSON object (list)"),
    "cameras_a_string": (_write("metadata.json", b'{"cameras": "wrist"}'), "metadata.json: cameras"),
    "camera_climbs_out": (_write("metadata.json", b'{"cameras": ["../../outside"]}'),
                          "metadata.json: cameras"),
    "result_a_string": (_write("metadata.json", b'{"cameras": ["wrist"], "result": "ok"}'),
                        "metadata.json: result"),
    "metadata_missing": (_remove("metadata.json"), "metadata.json is missing"),
    "frame_missing": (_remove("frames/wrist/0001.png"),
                      "steps.jsonl line 2: frames.wrist: frames/wrist/0001.png does not exist"),
}


@pytest.mark.parametrize("consumer", (*CONSUMERS, "stats"))
@pytest.mark.parametrize("case", sorted(DAMAGED_FILES))
def test_a_damaged_episode_is_one_error_naming_the_file_and_line(recorded, tmp_path, capsys,
                                                                 consumer, case):
    episode = copy_of(recorded, tmp_path)
    damage, where = DAMAGED_FILES[case]
    damage(episode)
    if consumer == "stats":
        if case == "frame_missing":
            pytest.skip("stats reads no frames")
        status, err = main(["dataset", "stats", str(episode.parent)]), capsys.readouterr().err
        result = status, err, None
    else:
        result = consume(consumer, episode, tmp_path, capsys)
    assert_refused(result, f"{episode}/{where}")


def test_a_frame_that_is_not_a_png_is_not_copied(recorded, tmp_path, capsys):
    episode = copy_of(recorded, tmp_path)
    (episode / "frames/wrist/0001.png").write_bytes(b"root:x:0:0:root:/root:/bin/bash\n")
    for consumer in ("showharness-rollouts", "lerobot"):
        assert_refused(consume(consumer, episode, tmp_path, capsys),
                       f"{episode}/steps.jsonl line 2", "frames/wrist/0001.png")


@pytest.mark.parametrize("cut", ["mid_row", "mid_character"])
def test_a_half_row_at_the_end_keeps_the_whole_rows_and_says_so(recorded, tmp_path, capsys, cut):
    """What a SIGKILL mid-write leaves: the reader keeps the whole rows."""
    episode = copy_of(recorded, tmp_path)
    data = (episode / "steps.jsonl").read_bytes()
    if cut == "mid_row":
        data = data[:-30]
    else:                                    # cut inside a two-byte UTF-8 character
        last = json.loads(data.splitlines()[-1])
        last["note"] = "é" * 40              # the row's last field
        data = b"".join(data.splitlines(keepends=True)[:-1]) + json.dumps(
            last, ensure_ascii=False).encode()[:-25]
        assert data.endswith(b"\xc3")
    (episode / "steps.jsonl").write_bytes(data)
    read = read_episode(episode)
    assert len(read.steps) == 2 and read.truncated_tail and not read.complete
    assert main(["dataset", "stats", str(episode.parent), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["incomplete"] == [str(episode)]
    out = tmp_path / "out.jsonl"
    assert main(["dataset", "export", str(episode.parent), "--format", "sft", "--out", str(out)]) == 0
    assert f"note: {episode}/steps.jsonl ends in a half-written row" in capsys.readouterr().err
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["step"] for r in rows] == [0, 1, 2] and not any(r["complete"] for r in rows)


def test_steps_without_metadata_in_a_tree_are_named(recorded, tmp_path, capsys):
    """A folder with recorded rows and no metadata.json is not passed over."""
    episode = copy_of(recorded, tmp_path)
    shutil.copytree(episode, tmp_path / "data" / "second")
    (tmp_path / "data" / "second" / "metadata.json").unlink()
    empty = tmp_path / "data" / "claimed"     # a run killed before its first write: nothing lost
    empty.mkdir()
    (empty / "steps.jsonl").write_text("")
    with pytest.raises(EpisodeError, match=f"{tmp_path / 'data' / 'second'}/metadata.json is missing"):
        find_episodes(tmp_path / "data")
    shutil.rmtree(tmp_path / "data" / "second")
    assert [e.path for e in find_episodes(tmp_path / "data")] == [episode]


def test_stats_on_a_damaged_row_through_the_cli(recorded, tmp_path):
    episode = copy_of(recorded, tmp_path)
    _middle_row(b"garbage")(episode)
    done = subprocess.run([sys.executable, "-m", "showharness_drake.cli", "dataset", "stats",
                           str(episode.parent)], capture_output=True, text=True, timeout=300,
                          env=os.environ)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == f"error: {episode}/steps.jsonl line 2 is not valid JSON (and not the " \
                          "last row, which a crash can leave half-written)\n"
