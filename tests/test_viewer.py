"""`showharness view`: real Drake episodes (scripted, a VLM over a real HTTP
model server, Ctrl-C'd, two-arm) served by the real viewer process on
127.0.0.1 and read back over HTTP; the reader's calls.jsonl; the eval
summary's links to each trial."""

import hashlib
import json
import os
import shutil
import socket
import subprocess
import sys
import webbrowser
from pathlib import Path

import httpx
import pytest

pytest.importorskip("fastapi", reason='view needs pip install -e ".[gumi]"')

from showharness_drake.cli import main  # noqa: E402
from showharness_drake.commands import view as view_command  # noqa: E402
from showharness_drake.data.episode_files import EpisodeError  # noqa: E402
from showharness_drake.data.episodes import read_episode  # noqa: E402
from showharness_drake.data.recorder import update_metadata  # noqa: E402
from showharness_drake.eval import write_report  # noqa: E402

import viewer_helpers as helpers  # noqa: E402

pytestmark = pytest.mark.slow       # a real server process and five recorded episodes
EPISODES = ("scripted", "vlm", "interrupted", "two_arm")


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """An eval-shaped folder: episodes/<name>/ for each kind of episode."""
    root = tmp_path_factory.mktemp("run")
    for name in EPISODES:
        getattr(helpers, f"record_{name}")(root / "episodes" / name)
    return root


@pytest.fixture(scope="module")
def served(run_folder):
    with helpers.running_view(run_folder, "--no-open") as (url, _):
        with httpx.Client(base_url=url, timeout=30) as client:
            yield client


def _tree(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_the_run_lists_every_episode_with_what_its_metadata_says(served, run_folder):
    listed = served.get("/api/episodes").json()
    assert [e["path"] for e in listed["episodes"]] == sorted(f"episodes/{n}" for n in EPISODES)
    by_name = {Path(e["path"]).name: e for e in listed["episodes"]}
    assert by_name["interrupted"]["status"] == "interrupted"
    assert by_name["scripted"]["policy"] == "scripted" and by_name["scripted"]["steps"] == 5
    assert by_name["two_arm"]["task"] == "tidy_the_table"
    page = served.get("/")
    assert page.status_code == 200 and "/static/app.js" in page.text


def test_each_step_holds_its_rows_frames_reasoning_and_calls(served, run_folder):
    for name in EPISODES:
        episode = read_episode(run_folder / "episodes" / name)
        shown = served.get("/api/episode", params={"path": f"episodes/{name}"}).json()
        numbers = list(dict.fromkeys(s["step"] for s in episode.steps))
        assert [s["step"] for s in shown["steps"]] == numbers, name
        for step in shown["steps"]:
            rows = [r for r in episode.records if r.step == step["step"]]
            assert [(r["arm"], r["token"], r["status"], r["reasoning"]) for r in step["rows"]] == \
                [(r.arm, r.token, r.status, r.reasoning) for r in rows]
            assert [r["applied"] for r in step["rows"]] == \
                [r.result["applied_translation"] for r in rows]
            assert [r["measured"] for r in step["rows"]] == \
                [r.result["measured_translation"] for r in rows]
            # Every view's frame at that step is the file its row names, byte for byte.
            for view in episode.views:
                frame = served.get("/api/frame", params={"path": f"episodes/{name}",
                                                         "row": step["row"], "view": view})
                assert frame.headers["content-type"] == "image/png"
                assert frame.content == episode.frame_path(step["row"], view).read_bytes()
            calls = [c for c in episode.calls if c["step"] == step["step"]]
            assert [(c["prompt"], c["answer"], c["role"]) for c in step["calls"]] == \
                [(c["request"]["prompt"], c["answer"], c["role"]) for c in calls]


def test_a_vlm_episode_shows_each_calls_prompt_and_answer(served, run_folder):
    shown = served.get("/api/episode", params={"path": "episodes/vlm"}).json()
    assert [s["rows"][0]["token"] for s in shown["steps"]] == ["MV_FWD", "MV_LEFT", "DONE"]
    for step, answer in zip(shown["steps"], helpers.ANSWERS):
        [call] = step["calls"]
        assert json.loads(call["answer"]) == answer
        assert "TASK: Pick up the red block" in call["prompt"] and call["model"] == "gpt-test"
        assert step["rows"][0]["reasoning"] == answer["reasoning"]


def test_a_two_arm_step_is_one_position_with_both_arms_rows(served, run_folder):
    shown = served.get("/api/episode", params={"path": "episodes/two_arm"}).json()
    assert shown["arms"] == ["left", "right"]
    assert shown["views"] == ["agentview", "left_wrist", "right_wrist"]
    assert all([r["arm"] for r in s["rows"]] == ["left", "right"] for s in shown["steps"])
    assert [r["token"] for r in shown["steps"][1]["rows"]] == ["MV_FWD", "GRASP"]


def test_an_interrupted_episode_shows_its_steps_and_says_it_has_no_end(served, run_folder):
    shown = served.get("/api/episode", params={"path": "episodes/interrupted"}).json()
    assert shown["status"] == "interrupted" and not shown["complete"]
    assert len(shown["steps"]) == 2 and shown["final"] == []
    final = served.get("/api/frame", params={"path": "episodes/interrupted", "view": "wrist",
                                             "final": 1})
    assert final.status_code == 404 and "no final frame" in final.json()["detail"]
    done = served.get("/api/frame", params={"path": "episodes/scripted", "view": "wrist",
                                            "final": 1})
    assert done.content == read_episode(run_folder / "episodes/scripted").final_frame_path(
        "wrist").read_bytes()


@pytest.fixture(scope="module")
def elsewhere(tmp_path_factory):
    """An episode outside the served folder."""
    return helpers.record_scripted(tmp_path_factory.mktemp("elsewhere") / "episode")


@pytest.mark.parametrize("path", ["..", "../..", "/etc", "/tmp/", "episodes/../..",
                                  "episodes/../../etc", "outside_link", "episodes/outside_link"])
def test_a_path_out_of_the_served_folder_is_refused(served, run_folder, elsewhere, path):
    for link in (run_folder / "outside_link", run_folder / "episodes" / "outside_link"):
        if not link.is_symlink():
            link.symlink_to(elsewhere)
    for route, params in (("/api/episode", {}), ("/api/frame", {"row": 0, "view": "wrist"})):
        answer = served.get(route, params={"path": path, **params})
        assert answer.status_code == 403, (route, path, answer.text)
        assert "must stay inside" in answer.json()["detail"]


def test_a_frame_a_row_names_out_of_its_episode_is_never_served(served, run_folder, tmp_path):
    secret = tmp_path / "secret.png"
    secret.write_bytes(b"not yours")
    damaged = run_folder / "episodes" / "damaged"
    if not damaged.exists():
        shutil.copytree(run_folder / "episodes" / "scripted", damaged)
        (damaged / "frames" / "wrist" / "0001.png").unlink()
        (damaged / "frames" / "wrist" / "0001.png").symlink_to(secret)
    answer = served.get("/api/frame", params={"path": "episodes/damaged", "row": 1, "view": "wrist"})
    assert answer.status_code == 404 and b"not yours" not in answer.content
    assert "must stay inside" in answer.json()["detail"]
    for params in ({"row": 99, "view": "wrist"}, {"row": 0, "view": "../../secret"}):
        answer = served.get("/api/frame", params={"path": "episodes/scripted", **params})
        assert answer.status_code == 404, params


def test_a_crashed_episode_shows_the_calls_of_the_unit_that_never_settled(served, run_folder):
    crashed = run_folder / "episodes" / "crashed"
    if not crashed.exists():           # killed (-9) after a call was logged, before its row
        shutil.copytree(run_folder / "episodes" / "vlm", crashed)
        update_metadata(crashed, status="running")
        for final in crashed.glob("frames/*/final.png"):
            final.unlink()
        last = read_episode(crashed).calls[-1]
        with open(crashed / "calls.jsonl", "a") as f:
            f.write(json.dumps(dict(last, step=3, answer="MV_UP")) + "\n")
        (crashed / "events.jsonl").write_text(json.dumps({"step": 1, "event": "plan"}) + "\n")
    shown = served.get("/api/episode", params={"path": "episodes/crashed"}).json()
    assert shown["status"] == "running" and shown["final"] == []
    assert [s["step"] for s in shown["steps"]] == [0, 1, 2, 3]
    unsettled = shown["steps"][3]
    assert unsettled["row"] is None and unsettled["rows"] == []
    assert [c["answer"] for c in unsettled["calls"]] == ["MV_UP"]
    assert shown["steps"][1]["events"] == [{"step": 1, "event": "plan"}]


def test_nothing_writes_and_another_host_is_refused(served, run_folder):
    before = _tree(run_folder / "episodes" / "scripted")
    for method in ("POST", "PUT", "DELETE", "PATCH"):
        for route in ("/api/episode", "/api/frame", "/api/episodes", "/"):
            answer = served.request(method, route, params={"path": "episodes/scripted"},
                                    content=b"{}")
            assert answer.status_code in (404, 405), (method, route)
    assert _tree(run_folder / "episodes" / "scripted") == before
    rebound = served.get("/api/episodes", headers={"host": "attacker.example:80"})
    assert rebound.status_code == 403


def test_an_episode_folder_is_served_alone(run_folder):
    folder = run_folder / "episodes" / "vlm"
    with helpers.running_view(folder, "--no-open") as (url, _):
        listed = httpx.get(url + "api/episodes").json()["episodes"]
        assert [e["path"] for e in listed] == [""]
        assert len(httpx.get(url + "api/episode").json()["steps"]) == 3


def test_without_a_display_the_viewer_serves_and_prints_the_url(run_folder):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "BROWSER")}
    with helpers.running_view(run_folder, env=env) as (url, lines):
        assert url.startswith("http://127.0.0.1:")
        assert httpx.get(url + "api/episodes").status_code == 200


def test_the_browser_is_opened_only_where_it_cannot_take_the_terminal(monkeypatch):
    opened = []

    class Recorder(webbrowser.BackgroundBrowser):
        def open(self, url, new=0, autoraise=True):
            opened.append(url)
            return True
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setattr(webbrowser, "get", lambda: Recorder("x"))
    view_command._open_in_a_browser("http://127.0.0.1:1/")
    assert opened == []                                      # no display
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(webbrowser, "get", lambda: webbrowser.GenericBrowser("lynx"))
    view_command._open_in_a_browser("http://127.0.0.1:1/")   # a text browser: not run
    monkeypatch.setattr(webbrowser, "get", lambda: Recorder("x"))
    view_command._open_in_a_browser("http://127.0.0.1:2/")
    for _ in range(100):
        if opened:
            break
        __import__("time").sleep(0.02)
    assert opened == ["http://127.0.0.1:2/"]


def test_bad_input_is_one_error_line(tmp_path, run_folder, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "file").write_text("x")
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    (damaged / "metadata.json").write_text("{not json")
    (damaged / "steps.jsonl").write_text("")
    for path, words in ((tmp_path / "missing", "is not a folder"), (tmp_path / "file", "is not a folder"),
                        (tmp_path / "empty", "holds none"), (damaged, "metadata.json is not valid JSON")):
        assert main(["view", str(path), "--no-open"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: PATH") and words in err[0], err
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run([sys.executable, "-m", "showharness_drake.cli", "view",
                               str(run_folder), "--port", str(port), "--no-open"],
                              capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stderr.startswith(f"error: --port {port}:")
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr


def test_without_fastapi_view_names_the_extra_to_install(run_folder, monkeypatch, capsys):
    for name in [m for m in sys.modules if m.startswith("showharness_drake.viewer")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "fastapi", None)        # its import now raises ImportError
    assert main(["view", str(run_folder), "--no-open"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'showharness-drake[gumi]'" in err[0]


# -- calls.jsonl through the reader ----------------------------------------------------

def test_the_reader_gives_the_calls_and_drops_only_a_cut_last_row(run_folder, tmp_path):
    folder = tmp_path / "vlm"
    shutil.copytree(run_folder / "episodes" / "vlm", folder)
    calls = read_episode(folder).calls
    assert [c["step"] for c in calls] == [0, 1, 2] and all("answer" in c for c in calls)
    assert read_episode(run_folder / "episodes" / "scripted").calls == []
    with open(folder / "calls.jsonl", "ab") as f:
        f.write(b'{"step": 3, "answ')                 # a crash mid-write
    assert len(read_episode(folder).calls) == 3
    lines = (folder / "calls.jsonl").read_bytes().split(b"\n")
    for bad, words in ((b"{oops", "line 2 is not valid JSON"),
                       (b'{"step": "two"}', "line 2: a row is a JSON object")):
        (folder / "calls.jsonl").write_bytes(b"\n".join([lines[0], bad, *lines[2:]]))
        with pytest.raises(EpisodeError, match=words):
            read_episode(folder).calls


# -- the eval summary links each trial -------------------------------------------------

def test_the_summary_links_each_trial_to_its_folder_and_the_view_command(run_folder, tmp_path):
    out = tmp_path / "eval"
    rows = []
    for trial, name in enumerate(("scripted", "vlm")):
        episode = f"episodes/{name}/block_to_plate/default/trial_{trial:02d}"
        shutil.copytree(run_folder / "episodes" / name, out / episode)
        rows.append({"policy": name, "task": "block_to_plate", "condition": "default",
                     "trial": trial, "success": False, "steps": trial + 3, "reason": "done",
                     "episode": episode})
    rows.append(dict(rows[0], trial=1, reason="error", episode="episodes/scripted/x/trial_01"))
    write_report(rows, out)
    md = (out / "summary.md").read_text()
    trials = md[md.index("## Trials"):]
    assert f"`showharness view {out}` lists them all." in trials
    lines = [line for line in trials.splitlines() if line.startswith("| ") and "trial_" in line]
    assert len(lines) == 3 and "| error |" in lines[2]
    for line, row in zip(lines, rows):
        link = line.split("](")[1].split(")")[0]
        assert (out / link).resolve() == (out / row["episode"]).resolve()
        command = line.split("`")[1]
        assert command == f"showharness view {out / row['episode']}"
    for row in rows[:2]:                 # the link is an episode the reader reads
        assert read_episode(out / row["episode"]).steps
    assert md.index("## Per policy") < md.index("## Trials")
