"""GUMI without a browser: the command strings, the take-over policy, and the
HTTP API of a real `showharness gumi` process (the original tool's
/api/step, /api/state, /snapshot/<view>) with its safety rules."""

import json
import signal
import time
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest

pytest.importorskip("fastapi", reason='GUMI needs pip install -e ".[gumi]"')

from showharness_drake.actions import parse_action  # noqa: E402
from showharness_drake.agent.policies import ScriptedPolicy  # noqa: E402
from showharness_drake.agent.policy import AwaitingInput, Decision  # noqa: E402
from showharness_drake.data.episodes import read_episode  # noqa: E402
from showharness_drake.gumi.keys import CommandError, parse_command  # noqa: E402
from showharness_drake.agent.policies.independent import IndependentArms  # noqa: E402
from showharness_drake.gumi.takeover import JointTakeoverPolicy, TakeoverPolicy  # noqa: E402

from gumi_helpers import gumi_process, running_gumi  # noqa: E402
from websockets.exceptions import InvalidStatus  # noqa: E402
from websockets.sync.client import connect as ws_connect  # noqa: E402


def test_command_strings():
    units = parse_command("w*3 a g")
    assert [u.action.token for u in units] == ["MV_FWD"] * 3 + ["MV_LEFT", "GRASP"]
    assert all(u.step is None for u in units)
    units = parse_command("MV_DOWN@coarse*2, x e@0.01 done")
    assert [(u.action.token, u.step) for u in units] == [
        ("MV_DOWN", "coarse"), ("MV_DOWN", "coarse"), ("ROTATE_CW", None), ("MV_DOWN", 0.01),
        ("DONE", None)]
    assert parse_command("MV_FWD+MV_LEFT")[0].action.is_composite
    for bad, match in (("w*0", "repeat"), ("jump", "unknown action 'jump'"), ("", "empty"),
                       ("w@huge", "fine, coarse or metres"), ("w@0.5", "outside"),
                       ("w " * 300, "characters"), ("w*20 " * 4, "more than 64")):
        with pytest.raises(CommandError, match=match):
            parse_command(bad)


def test_command_strings_address_arms():
    arms = ("left", "right")
    units = parse_command("left: w*2 g; right: a", arms)
    assert [(u.arm, u.action.token) for u in units] == [
        ("left", "MV_FWD"), ("left", "MV_FWD"), ("left", "GRASP"), ("right", "MV_LEFT")]
    units = parse_command("e L:w R:f ROTATE_CW:x", arms)     # a unique prefix; an axis is no arm
    assert [(u.arm, u.action.token) for u in units] == [
        (None, "MV_DOWN"), ("left", "MV_FWD"), ("right", "STILL"), ("right", "ROTATE_CW:x")]
    for bad, rig, match in (("top:w", arms, "not an arm of this rig; the arms are left, right"),
                            (":w", arms, "name the arm"),
                            ("left:w", ("panda",), "one arm")):
        with pytest.raises(CommandError, match=match):
            parse_command(bad, rig)


class _Obs:
    def __init__(self, step):
        self.step, self.time = step, step * 0.3


def test_takeover_policy_sources_and_events():
    events = []
    policy = TakeoverPolicy(ScriptedPolicy(["MV_UP", "MV_LEFT", "MV_DOWN"]))
    policy.reset("task", 0)
    policy.attach_logs(lambda r: None, events.append)
    first = policy.decide(_Obs(0))
    assert first.info["source"] == "scripted" and first.actions[0].token == "MV_UP"
    policy.set_mode("paused")
    with pytest.raises(AwaitingInput):
        policy.decide(_Obs(1))
    assert policy.waiting
    policy.submit(Decision((parse_action("GRASP"),)))      # a unit from the person: take-over
    taken = policy.decide(_Obs(1))
    assert taken.info["source"] == "human" and policy.mode == "human"
    with pytest.raises(AwaitingInput):                    # taken over: waits for the person
        policy.decide(_Obs(2))
    policy.set_mode("policy")
    assert policy.decide(_Obs(2)).info["source"] == "scripted"
    assert [e["event"] for e in events] == ["pause", "take_over", "hand_back"]
    assert [e["step"] for e in events] == [1, 1, 2]
    human_only = TakeoverPolicy()
    assert human_only.name == "human" and human_only.mode == "human"
    with pytest.raises(ValueError, match="--policy"):
        human_only.set_mode("policy")


def test_joint_takeover_policy_per_arm_units():
    events = []
    inner = IndependentArms({"left": ScriptedPolicy(["MV_UP", "MV_DOWN"]),
                             "right": ScriptedPolicy(["MV_LEFT"])})
    policy = JointTakeoverPolicy(("left", "right"), inner)
    policy.reset("task", 0)
    policy.attach_logs(lambda r: None, events.append)
    both = {"left": _Obs(0), "right": _Obs(0)}
    first = policy.decide_joint(both)
    assert {a: (d.actions[0].token, d.info["source"]) for a, d in first.items()} == {
        "left": ("MV_UP", "scripted"), "right": ("MV_LEFT", "scripted")}
    policy.submit({"right": Decision((parse_action("GRASP"),))})     # the person takes over
    taken = policy.decide_joint({"left": _Obs(1), "right": _Obs(1)})
    assert list(taken) == ["right"] and taken["right"].info["source"] == "human"
    with pytest.raises(AwaitingInput):
        policy.decide_joint({"left": _Obs(2), "right": _Obs(2)})
    assert policy.waiting and policy.pending == 0
    policy.set_mode("policy")
    handed = policy.decide_joint({"left": _Obs(2)})                 # right said DONE meanwhile
    assert list(handed) == ["left"] and handed["left"].actions[0].token == "MV_DOWN"
    assert [(e["event"], e["step"]) for e in events] == [("take_over", 1), ("hand_back", 2)]


@pytest.fixture(scope="module")
def gumi(tmp_path_factory):
    out = tmp_path_factory.mktemp("gumi")
    with running_gumi(out, "--seed", "3", "--rate", "4") as (url, lines):
        yield url, out


def test_http_api_steps_and_state(gumi):
    url, out = gumi
    state = httpx.get(url + "api/state").json()
    assert state["step"] == 0 and state["cap"] == 50 and state["views"] == ["agentview", "wrist"]
    assert state["mode"] == "human" and state["running"]
    after = httpx.post(url + "api/step", json={"command": "q*2 a"}, timeout=60).json()
    assert after["step"] == 3 and [r["token"] for r in after["history"]] == \
        ["MV_UP", "MV_UP", "MV_LEFT"]
    assert after["last"]["status"] == "ok" and after["history"][0]["source"] == "human"
    # The original tool posts the bare string.
    after = httpx.post(url + "api/step", content="d@coarse", timeout=60).json()
    assert after["step"] == 4 and after["last"]["step_size"] == pytest.approx(0.04)

    response = httpx.get(url + "snapshot/wrist")
    assert response.status_code == 200 and response.headers["content-type"] == "image/jpeg"
    image = cv2.imdecode(np.frombuffer(response.content, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (256, 256, 3)

    episode = read_episode(state["episode"])
    assert episode.tokens == ["MV_UP", "MV_UP", "MV_LEFT", "MV_RIGHT"]
    assert all(episode.source(s) == "human" for s in episode.steps)
    assert all(episode.frame_path(s, v).is_file() for s in episode.steps for v in episode.views)


def test_http_api_refuses_bad_requests(gumi):
    url, _ = gumi
    bad_view = httpx.get(url + "snapshot/top")
    assert bad_view.status_code == 404 and "agentview, wrist" in bad_view.json()["detail"]
    bad_token = httpx.post(url + "api/step", json={"command": "w jump"})
    assert bad_token.status_code == 422 and "'jump'" in bad_token.json()["detail"]
    too_big = httpx.post(url + "api/step", content="w " * 4000)
    assert too_big.status_code == 413
    too_long = httpx.post(url + "api/step", json={"command": "w " * 300})
    assert too_long.status_code == 422 and "characters" in too_long.json()["detail"]
    cross = httpx.post(url + "api/step", json={"command": "w"},
                       headers={"Origin": "http://example.org"})
    assert cross.status_code == 403 and "cross-origin" in cross.json()["detail"]
    rebinding = httpx.get(url + "api/state", headers={"Host": "attacker.example:80"})
    assert rebinding.status_code == 403
    assert httpx.get(url + "api/state").json()["step"] >= 0      # nothing of that ran
    spec = httpx.get(url + "openapi.json").json()
    assert {"/api/step", "/api/state", "/snapshot/{view}"} <= set(spec["paths"])


def test_http_mark_discard_and_new(gumi):
    url, out = gumi
    state = httpx.post(url + "api/episode", json={"action": "new", "seed": 7}, timeout=60).json()
    assert state["seed"] == 7 and state["step"] == 0
    first = state["episode"]
    httpx.post(url + "api/step", json={"command": "q"}, timeout=60)
    state = httpx.post(url + "api/episode", json={"action": "discard"}, timeout=60).json()
    assert state["seed"] == 7 and state["step"] == 0 and state["episode"] != first
    assert not (out / first).exists()
    httpx.post(url + "api/step", json={"command": "q"}, timeout=60)
    # Marking a running episode ends it with DONE, then records the person's mark.
    state = httpx.post(url + "api/episode", json={"action": "mark", "success": False},
                       timeout=120).json()
    assert state["outcome"]["reason"] == "done" and state["mark"] == {"success": False}
    episode = read_episode(state["episode"])
    assert episode.tokens == ["MV_UP", "DONE"] and episode.complete
    assert episode.metadata["mark"]["success"] is False and episode.success is False
    ended = httpx.post(url + "api/step", json={"command": "w"})
    assert ended.status_code == 409 and "has ended" in ended.json()["detail"]
    bad = httpx.post(url + "api/episode", json={"action": "mark", "success": "yes"})
    assert bad.status_code == 422


def test_off_loopback_needs_the_token(tmp_path):
    # Bound to every interface; the test talks to it through loopback only.
    with running_gumi(tmp_path, "--host", "0.0.0.0") as (url, lines):
        printed = "".join(lines)
        assert "not loopback" in printed and "?token=" in url
        token = url.split("?token=")[1]
        local = url.replace("0.0.0.0", "127.0.0.1").split("?")[0]
        assert httpx.get(local + "api/state").status_code == 401
        assert httpx.get(local + "snapshot/wrist").status_code == 401
        assert httpx.get(local + "api/state", headers={"Authorization": "Bearer nope"}).status_code == 401
        ok = httpx.get(local + "api/state", headers={"Authorization": f"Bearer {token}"})
        assert ok.status_code == 200 and ok.json()["step"] == 0
        assert httpx.get(local + f"api/state?token={token}").status_code == 200
        socket_url = local.replace("http://", "ws://") + "ws"
        with pytest.raises(InvalidStatus):
            ws_connect(socket_url, open_timeout=10)
        with ws_connect(socket_url + f"?token={token}", open_timeout=10) as ws:
            assert json.loads(ws.recv(timeout=10))["type"] == "hello"


def test_ctrl_c_closes_the_open_episode_and_exits_130(tmp_path):
    with gumi_process(tmp_path, "--rate", "4", stop=signal.SIGINT, status=130) as (url, _, _):
        state = httpx.post(url + "api/step", json={"command": "q e"}, timeout=60).json()
    # gumi_process stopped it with SIGINT and checked it exited 130, as sim does.
    episode = read_episode(state["episode"])
    assert episode.status == "interrupted" and not episode.complete
    assert episode.tokens == ["MV_UP", "MV_DOWN"]
    assert episode.metadata["result"]["reason"] == "interrupted"


def test_bad_options_are_one_error_line(capsys):
    from showharness_drake.cli import main
    assert main(["gumi", "--policy", "teleport", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "teleport" in err and err.count("\n") == 1
    assert main(["gumi", "--task", "no_such_task", "--port", "0"]) == 2
    assert "no_such_task" in capsys.readouterr().err
    assert main(["gumi", "--policy", "ft", "--port", "0"]) == 2       # which run?
    assert "--model-path" in capsys.readouterr().err
    assert main(["gumi", "--tokens", "MV_UP", "--port", "0"]) == 2    # tokens for a person?
    assert "--policy scripted" in capsys.readouterr().err
    for seed in ("-1", str(2 ** 32)):                  # the seeds /api/episode takes
        assert main(["gumi", "--seed", seed, "--port", "0"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: --seed") and err.count("\n") == 1


@pytest.fixture(scope="module")
def dual_gumi(tmp_path_factory):
    out = tmp_path_factory.mktemp("gumi_dual")
    with running_gumi(out, "--scenario", "agilex_dual_sim", "--task", "tidy_the_table",
                      "--rate", "4") as (url, lines):
        yield url, out


def test_two_arm_rig_over_http(dual_gumi):
    url, _ = dual_gumi
    state = httpx.get(url + "api/state").json()
    assert state["views"] == ["agentview", "left_wrist", "right_wrist"]
    assert sorted(state["arms"]) == ["left", "right"] and state["arm"] == "left"
    start = {arm: s["gripper_width"] for arm, s in state["arms"].items()}
    assert all(width > 0.01 for width in start.values())
    # The left arm moves up twice while the right holds; then the right grasps alone.
    after = httpx.post(url + "api/step", json={"command": "left: q*2; right: g"}, timeout=120).json()
    assert after["step"] == 2
    assert [(r["step"], r["arm"], r["token"]) for r in after["history"]] == [
        (0, "left", "MV_UP"), (0, "right", "GRASP"), (1, "left", "MV_UP"), (1, "right", "STILL")]
    assert {r["source"] for r in after["history"]} == {"human"}
    assert after["arms"]["right"]["gripper_width"] < start["right"] - 0.01
    assert after["arms"]["left"]["gripper_width"] == pytest.approx(start["left"], abs=2e-3)
    assert after["arms"]["left"]["last"]["token"] == "MV_UP"
    # Unaddressed units go to the selected arm.
    selected = httpx.post(url + "api/arm", json={"arm": "right"}).json()
    assert selected["arm"] == "right"
    after = httpx.post(url + "api/step", content="e", timeout=120).json()
    assert [(r["arm"], r["token"]) for r in after["history"][4:]] == [
        ("left", "STILL"), ("right", "MV_DOWN")]
    episode = read_episode(after["episode"])
    rows = [(s["step"], s["arm"], s["token"]) for s in episode.steps]
    assert rows == [(r["step"], r["arm"], r["token"]) for r in after["history"]]
    assert episode.views == ["agentview", "left_wrist", "right_wrist"]
    for view in episode.views:
        assert httpx.get(url + f"snapshot/{view}").headers["content-type"] == "image/jpeg"


def test_two_arm_rig_refuses_unknown_arms(dual_gumi):
    url, _ = dual_gumi
    before = httpx.get(url + "api/state").json()["step"]
    bad = httpx.post(url + "api/step", json={"command": "left:w top:a"})
    assert bad.status_code == 422 and "'top' is not an arm" in bad.json()["detail"]
    assert "left, right" in bad.json()["detail"]
    bad = httpx.post(url + "api/arm", json={"arm": "middle"})
    assert bad.status_code == 422 and "unknown arm 'middle'" in bad.json()["detail"]
    state = httpx.get(url + "api/state").json()
    assert state["step"] == before and state["arm"] in ("left", "right")   # nothing of that ran


def test_two_arm_policy_mode_take_over_and_hand_back(tmp_path):
    """A joint policy (the scripted one, per arm) drives the rig; a command
    takes over both arms for one decision; the page's hand-back returns it."""
    script = ["MV_UP", "MV_DOWN"] * 5
    with running_gumi(tmp_path, "--scenario", "agilex_dual_sim", "--task", "tidy_the_table",
                      "--policy", "scripted", "--tokens", *script, "--rate", "4",
                      "--autostart") as (url, _):
        while httpx.get(url + "api/state").json()["step"] < 1:   # the policy has driven
            time.sleep(0.05)
        taken = httpx.post(url + "api/step", json={"command": "right: g"}, timeout=120).json()
        assert taken["mode"] == "human" and not taken["executing"]
        at = taken["step"] - 1
        assert [(r["arm"], r["token"], r["source"]) for r in taken["history"] if r["step"] == at] \
            == [("left", "STILL", "human"), ("right", "GRASP", "human")]
        with ws_connect(url.replace("http://", "ws://") + "ws", open_timeout=10) as ws:
            ws.send(json.dumps({"type": "mode", "mode": "policy"}))
            while True:
                message = ws.recv(timeout=120)
                if isinstance(message, str) and json.loads(message).get("outcome"):
                    break
    episode = read_episode(taken["episode"])
    sources = [(s["step"], episode.source(s)) for s in episode.steps]
    assert {source for step, source in sources if step < at} == {"scripted"}
    assert {source for step, source in sources if step > at} == {"scripted"}
    assert episode.tokens[-2:] == ["DONE", "DONE"] and episode.metadata["result"]["reason"] == "done"
    events = [json.loads(l) for l in (Path(taken["episode"]) / "events.jsonl").read_text().splitlines()]
    assert [(e["event"], e["step"]) for e in events] == [("take_over", at), ("hand_back", at + 1)]
