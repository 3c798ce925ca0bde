"""GUMI end to end in a real browser: Debian's Chromium driven by Playwright
presses keys in the page of a real `showharness gumi` process, and the
tests read the episode folder it recorded."""

import json
import os
from pathlib import Path

import httpx
import numpy as np
import pytest

pytest.importorskip("fastapi", reason='GUMI needs pip install -e ".[gumi]"')
sync_api = pytest.importorskip("playwright.sync_api", reason="make test installs Playwright")

from showharness_drake.agent.policies import OraclePolicy  # noqa: E402
from showharness_drake.data.episodes import read_episode  # noqa: E402
from showharness_drake.episode import run_episode  # noqa: E402
from showharness_drake.gumi.keys import KEYS  # noqa: E402
from showharness_drake.paths import DEFAULT_SCENARIO  # noqa: E402
from showharness_drake.scenario import load_scenario  # noqa: E402
from showharness_drake.tasks import get_task  # noqa: E402
from showharness_drake.tasks.trial import prepare_trial  # noqa: E402

from gumi_helpers import CHROMIUM, launch_chromium, running_gumi  # noqa: E402

pytestmark = pytest.mark.skipif(not os.path.exists(CHROMIUM),
                                reason=f"{CHROMIUM} missing: `make test` installs Debian's chromium")
# Enter says DONE: the person ends the episode, as the oracle they replay did.
KEY_OF = {**{token: key for key, token in KEYS.items() if len(key) == 1}, "DONE": "Enter"}
SEED = 3
WAIT = 120_000          # ms


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as playwright:
        browser = launch_chromium(playwright)
        yield browser
        browser.close()


@pytest.fixture(scope="module")
def oracle_run(tmp_path_factory):
    """What the oracle plays on SEED: the keys a person presses to replay it."""
    scenario = load_scenario(DEFAULT_SCENARIO)
    task = get_task("block_to_plate")
    out = tmp_path_factory.mktemp("oracle") / "episode"
    result = run_episode(prepare_trial(scenario, task, seed=SEED),
                         OraclePolicy.for_task(scenario.embodiment, task), out)
    assert result.success
    return read_episode(out)


def _wait_ended(page):
    page.wait_for_function("document.body.dataset.ended === 'yes'", timeout=WAIT)


def test_keyboard_drives_a_whole_block_to_plate(browser, oracle_run, tmp_path):
    coarse = 0.04
    with running_gumi(tmp_path, "--seed", str(SEED), "--rate", "3") as (url, _):
        page = browser.new_page()
        page.goto(url)
        page.wait_for_function("document.body.dataset.controller === 'yes'", timeout=WAIT)
        assert page.inner_text("#badge-step") == "step 0/50"
        size = "fine"
        for step in oracle_run.steps:
            token = step["token"]
            if step["kind"] == "move":
                wanted = "coarse" if step["step_size"] == pytest.approx(coarse) else "fine"
                if wanted != size:
                    page.keyboard.press("c")
                    size = wanted
            page.keyboard.press(KEY_OF[token])
        _wait_ended(page)
        assert "success" in page.inner_text("#outcome")
        assert page.inner_text("#badge-step") == f"step {len(oracle_run.steps)}/50"
        # The views streamed while the units executed, not once per unit.
        for view in ("agentview", "wrist"):
            frames = page.eval_on_selector(f"#view-{view}", "e => Number(e.dataset.frames)")
            assert frames > 2 * len(oracle_run.steps)
        assert page.inner_text("#history tr:first-child td:nth-child(5)") == "human"
        page.click("#mark-success")
        page.wait_for_function("document.getElementById('outcome').textContent.includes('marked success')",
                               timeout=WAIT)
        folder = Path(page.inner_text("#folder"))
        page.close()

    episode = read_episode(folder)
    assert episode.tokens == oracle_run.tokens
    moves = lambda e: [s["step_size"] for s in e.steps if s["kind"] == "move"]
    assert moves(episode) == pytest.approx(moves(oracle_run))
    assert {episode.source(s) for s in episode.steps} == {"human"}
    assert episode.complete and episode.metadata["result"]["success"] is True
    assert episode.metadata["mark"]["success"] is True and episode.success
    # Each row's frames are the views before its unit: the scenes the oracle
    # saw before the same units (up to the few ms the arm waited for a key).
    assert all(episode.frame_path(s, v).is_file() for s in episode.steps for v in episode.views)
    for k in (0, 10, len(episode.steps) - 1):
        difference = np.abs(episode.frame(k, "wrist").astype(int) - oracle_run.frame(k, "wrist"))
        assert difference.mean() < 2.0, k
    assert episode.final_frame("wrist") is not None


def test_policy_mode_pause_take_over_and_hand_back(browser, tmp_path):
    with running_gumi(tmp_path, "--policy", "oracle", "--seed", str(SEED), "--rate", "2") as (url, _):
        page = browser.new_page()
        page.goto(url)
        page.wait_for_function("Number(document.body.dataset.step) >= 4", timeout=WAIT)
        assert "oracle drives" in page.inner_text("#badge-mode")
        page.keyboard.press(" ")
        page.wait_for_function("document.body.dataset.mode === 'paused' && "
                               "document.body.dataset.executing === 'no'", timeout=WAIT)
        paused_at = int(page.evaluate("document.body.dataset.step"))
        page.keyboard.press("q")                   # a move key takes over
        page.keyboard.press("e")
        page.wait_for_function(f"Number(document.body.dataset.step) === {paused_at + 2} && "
                               "document.body.dataset.executing === 'no'", timeout=WAIT)
        assert page.evaluate("document.body.dataset.mode") == "human"
        assert page.inner_text("#badge-mode") == "you drive"
        page.keyboard.press("h")                   # hand back to the oracle
        _wait_ended(page)
        assert "success" in page.inner_text("#outcome")
        folder = Path(page.inner_text("#folder"))
        page.close()

    episode = read_episode(folder)
    sources = [episode.source(s) for s in episode.steps]
    assert sources[:paused_at] == ["oracle"] * paused_at
    assert sources[paused_at:paused_at + 2] == ["human", "human"]
    assert episode.tokens[paused_at:paused_at + 2] == ["MV_UP", "MV_DOWN"]
    assert set(sources[paused_at + 2:]) == {"oracle"} and len(sources) > paused_at + 2
    assert episode.metadata["policy"] == "oracle" and episode.success
    events = [json.loads(l) for l in (folder / "events.jsonl").read_text().splitlines()]
    assert [(e["event"], e["step"]) for e in events] == [
        ("pause", paused_at), ("take_over", paused_at), ("hand_back", paused_at + 2)]


def test_one_page_controls_the_others_watch(browser, tmp_path):
    with running_gumi(tmp_path, "--rate", "4") as (url, _):
        first, second = browser.new_page(), browser.new_page()
        first.goto(url)
        first.wait_for_function("document.body.dataset.controller === 'yes'", timeout=WAIT)
        second.goto(url)
        second.wait_for_function("document.body.dataset.connected === 'yes'", timeout=WAIT)
        assert second.evaluate("document.body.dataset.controller") == "no"
        assert "watching (2 pages)" in second.inner_text("#badge-role")
        second.keyboard.press("w")
        second.wait_for_function("document.getElementById('error').textContent.includes("
                                 "'another page is in control')", timeout=WAIT)
        # A script over HTTP is another client too: the page in control decides.
        refused = httpx.post(url + "api/step", json={"command": "w"})
        assert refused.status_code == 409 and "in control" in refused.json()["detail"]
        first.keyboard.press("q")
        for page in (first, second):
            page.wait_for_function("document.body.dataset.step === '1' && "
                                   "document.body.dataset.executing === 'no'", timeout=WAIT)
        assert second.inner_text("#history tr:first-child td:nth-child(3)") == "MV_UP"
        first.close()                              # control passes to the page still open
        second.wait_for_function("document.body.dataset.controller === 'yes'", timeout=WAIT)
        second.fill("#chunk", "a*2")
        second.press("#chunk", "Enter")
        second.wait_for_function("document.body.dataset.step === '3'", timeout=WAIT)
        second.close()


def test_the_page_needs_the_token_off_loopback(browser, tmp_path):
    with running_gumi(tmp_path, "--host", "0.0.0.0", "--token", "s3cret") as (url, _):
        local = url.replace("0.0.0.0", "127.0.0.1")
        page = browser.new_page()
        response = page.goto(local.split("?")[0])
        assert response.status == 401
        page.goto(local)                           # ?token=s3cret: the page and its socket
        page.wait_for_function("document.body.dataset.controller === 'yes'", timeout=WAIT)
        page.keyboard.press("q")
        page.wait_for_function("document.body.dataset.step === '1'", timeout=WAIT)
        page.close()


def test_watching_a_vlm_and_taking_over(browser, tmp_path):
    """A VLM (behind a real OpenAI-wire server on 127.0.0.1) drives; the page
    shows its reasoning; the person pauses, takes over, hands back."""
    from fake_providers import FakeOpenAIServer

    flags = {"finish": False, "calls": 0}
    plan = {"subgoals": [{"id": "look", "target": "red block", "affordance": "block body",
                          "motion": "GRASP", "description": "hover", "completion": "never"}]}

    def answer(request):
        text = FakeOpenAIServer.request_text(request)
        if "ROLE: SubgoalPlanner" in text:
            return "```json\n" + json.dumps(plan) + "\n```"
        flags["calls"] += 1
        unit = "DONE" if flags["finish"] else ("MV_UP", "MV_DOWN")[flags["calls"] % 2]
        return json.dumps({"decision": unit, "reasoning": f"hovering, call {flags['calls']}",
                           "stage_complete": False})

    with FakeOpenAIServer(answer) as server, running_gumi(
            tmp_path, "--policy", "vlm", "--backend", "vllm", "--base-url", server.base_url,
            "--model", "fake-vl", "--rate", "4") as (url, _):
        page = browser.new_page()
        page.goto(url)
        page.wait_for_function("Number(document.body.dataset.step) >= 2", timeout=WAIT)
        assert "vlm drives" in page.inner_text("#badge-mode")
        assert "hovering, call" in page.inner_text("#history")
        page.keyboard.press(" ")
        page.wait_for_function("document.body.dataset.mode === 'paused' && "
                               "document.body.dataset.executing === 'no'", timeout=WAIT)
        paused_at = int(page.evaluate("document.body.dataset.step"))
        page.keyboard.press("a")
        page.wait_for_function(f"Number(document.body.dataset.step) === {paused_at + 1} && "
                               "document.body.dataset.executing === 'no'", timeout=WAIT)
        flags["finish"] = True
        page.keyboard.press("h")
        _wait_ended(page)
        assert "(done)" in page.inner_text("#outcome")
        folder = Path(page.inner_text("#folder"))
        page.close()

    episode = read_episode(folder)
    sources = [episode.source(s) for s in episode.steps]
    assert sources == ["vlm"] * paused_at + ["human", "vlm"]
    assert episode.tokens[paused_at:] == ["MV_LEFT", "DONE"]
    assert episode.steps[0]["reasoning"].startswith("hovering, call")
    events = [json.loads(l) for l in (folder / "events.jsonl").read_text().splitlines()]
    assert [(e["event"], e["step"]) for e in events if e.get("event") in
            ("pause", "take_over", "hand_back")] == [
        ("pause", paused_at), ("take_over", paused_at), ("hand_back", paused_at + 1)]
    calls = (folder / "calls.jsonl").read_text().splitlines()
    assert len(calls) >= paused_at + 1


def test_two_arm_rig_arm_selector_and_keys(browser, tmp_path):
    """On the two-arm rig the page shows every camera and an arm selector; a
    key drives the selected arm while the other holds STILL."""
    with running_gumi(tmp_path, "--scenario", "agilex_dual_sim", "--task", "tidy_the_table",
                      "--rate", "4") as (url, _):
        page = browser.new_page()
        page.goto(url)
        page.wait_for_function("document.body.dataset.controller === 'yes'", timeout=WAIT)
        assert page.is_visible("#arm-panel") and page.evaluate("document.body.dataset.arm") == "left"
        idle = lambda step: page.wait_for_function(
            f"document.body.dataset.step === '{step}' && document.body.dataset.executing === 'no'",
            timeout=WAIT)
        page.keyboard.press("Tab")                    # select the right arm
        page.wait_for_function("document.body.dataset.arm === 'right'", timeout=WAIT)
        page.keyboard.press("e")
        idle(1)
        page.check('input[name="arm"][value="left"]')   # the selector, then a key again
        page.wait_for_function("document.body.dataset.arm === 'left'", timeout=WAIT)
        page.keyboard.press("q")
        idle(2)
        page.keyboard.press("2")
        page.wait_for_function("document.body.dataset.arm === 'right'", timeout=WAIT)
        page.fill("#chunk", "left: f; right: g")
        page.press("#chunk", "Enter")
        idle(3)
        assert "GRASP" in page.inner_text("#arm-status tr:nth-child(2)")
        for view in ("agentview", "left_wrist", "right_wrist"):
            frames = page.eval_on_selector(f"#view-{view}", "e => Number(e.dataset.frames)")
            assert frames > 3, view
        page.click("#mark-failure")
        _wait_ended(page)
        folder = Path(page.inner_text("#folder"))
        page.close()

    episode = read_episode(folder)
    assert [(s["step"], s["arm"], s["token"]) for s in episode.steps] == [
        (0, "left", "STILL"), (0, "right", "MV_DOWN"), (1, "left", "MV_UP"), (1, "right", "STILL"),
        (2, "left", "STILL"), (2, "right", "GRASP"), (3, "left", "DONE"), (3, "right", "DONE")]
    assert {episode.source(s) for s in episode.steps} == {"human"}
    assert episode.metadata["mark"]["success"] is False and episode.complete
    assert all(episode.frame_path(s, v).is_file() for s in episode.steps for v in episode.views)
