"""GUMI in policy mode holds the policy before its first unit until a page
opens its live connection (a person sees the episode from its start);
`--autostart` drives at once. A real `showharness gumi` process on 127.0.0.1,
its HTTP API and WebSocket: no browser needed."""

import json
import time
from pathlib import Path

import httpx
import pytest

pytest.importorskip("fastapi", reason='GUMI needs pip install -e ".[gumi]"')

from gumi_helpers import running_gumi  # noqa: E402
from showharness_drake.data.episodes import read_episode  # noqa: E402
from websockets.sync.client import connect as ws_connect  # noqa: E402

SCRIPT = ["--policy", "scripted", "--tokens", "MV_UP", "MV_DOWN", "--rate", "4"]


def _until(url: str, predicate, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        state = httpx.get(url + "api/state").json()
        if predicate(state) or time.monotonic() > deadline:
            return state
        time.sleep(0.05)


@pytest.mark.slow
def test_the_policy_waits_for_a_page_then_drives_from_its_first_unit(tmp_path):
    with running_gumi(tmp_path, *SCRIPT) as (url, lines):
        assert "scripted starts when a page connects" in "".join(lines)
        state = httpx.get(url + "api/state").json()
        assert state["waiting_for_page"] and state["mode"] == "paused"
        time.sleep(1.5)                        # six units' worth of time at --rate 4
        state = httpx.get(url + "api/state").json()
        assert state["step"] == 0 and state["history"] == [] and state["waiting_for_page"]
        with ws_connect(url.replace("http://", "ws://") + "ws", open_timeout=10) as ws:
            while True:                        # the page watches the episode to its end
                message = ws.recv(timeout=120)
                if isinstance(message, str) and json.loads(message).get("outcome"):
                    break
        state = httpx.get(url + "api/state").json()
    assert not state["waiting_for_page"]
    episode = read_episode(state["episode"])
    assert episode.tokens == ["MV_UP", "MV_DOWN", "DONE"]
    assert {episode.source(s) for s in episode.steps} == {"scripted"}
    # A start, not a pause and a resume: no take-over event was recorded.
    assert not (Path(state["episode"]) / "events.jsonl").exists() or \
        (Path(state["episode"]) / "events.jsonl").read_text().strip() == ""


@pytest.mark.slow
def test_autostart_drives_without_a_page(tmp_path):
    with running_gumi(tmp_path, *SCRIPT, "--autostart") as (url, lines):
        assert "starts when a page connects" not in "".join(lines)
        state = _until(url, lambda s: s["outcome"] is not None)
    assert state["outcome"]["reason"] == "done" and not state["waiting_for_page"]
    assert [r["token"] for r in state["history"]] == ["MV_UP", "MV_DOWN", "DONE"]
