"""GUMI on a hardware rig: a real `showharness gumi` process drives franky-sim
(a simulated FR3 behind the real libfranka protocol, on a loopback address)
through the HardwareStation, and Debian's Chromium presses the keys."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import httpx
import numpy as np
import pytest

pytest.importorskip("fastapi", reason='GUMI needs pip install -e ".[gumi]"')
pytest.importorskip("franky")
pytest.importorskip("franky_sim")
sync_api = pytest.importorskip("playwright.sync_api", reason="make test installs Playwright")

from franky_sim_helpers import (  # noqa: E402,F401 (sim: the server fixture)
    franky_sim_scenario, sim, write_franky_sim_scenario)
from gumi_helpers import CHROMIUM, launch_chromium, running_gumi  # noqa: E402

from showharness_drake.data.episodes import read_episode  # noqa: E402
from showharness_drake.scenario import load_scenario  # noqa: E402
from showharness_drake.station.hardware.drivers import DriverFault  # noqa: E402
from showharness_drake.station.hardware.franka import FrankaArm  # noqa: E402

WAIT = 120_000          # ms


@pytest.fixture
def scenario_file(sim, tmp_path):
    path = tmp_path / "franky_sim.yaml"
    write_franky_sim_scenario(franky_sim_scenario(sim.host, tmp_path / "frames"), path)
    return path


def _state(url):
    return httpx.get(url + "api/state", timeout=30).json()


def _wait_for(url, check, timeout=60.0):
    deadline = time.monotonic() + timeout
    while True:
        state = _state(url)
        if check(state):
            return state
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up waiting; last state: {state}")
        time.sleep(0.2)


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"{CHROMIUM} missing: `make test` installs it")
def test_keys_in_the_page_move_the_real_arm_and_the_person_marks_the_episode(scenario_file, tmp_path):
    out = tmp_path / "gumi"
    with sync_api.sync_playwright() as playwright, \
            running_gumi(out, "--scenario", str(scenario_file), "--yes") as (url, _):
        browser = launch_chromium(playwright)
        page = browser.new_page()
        page.goto(url)
        page.wait_for_function("document.body.dataset.controller === 'yes'", timeout=WAIT)
        assert page.inner_text("#badge-station") == "real robot"
        # Idle, the views stay live: the cameras' frames keep coming (in
        # simulation nothing would be drawn until a unit runs).
        frames = lambda: page.eval_on_selector("#view-wrist", "e => Number(e.dataset.frames)")
        before = frames()
        page.wait_for_timeout(1500)
        assert frames() > before + 2
        page.keyboard.press("q")                        # MV_UP, the fine step
        state = _wait_for(url, lambda s: s["step"] == 1 and not s["executing"])
        assert state["station"] == "hardware" and state["history"][0]["token"] == "MV_UP"
        assert state["history"][0]["status"] == "ok"
        page.keyboard.press("Enter")                    # DONE
        page.wait_for_function("document.body.dataset.ended === 'yes'", timeout=WAIT)
        assert "success unknown" in page.inner_text("#outcome")
        page.click("#mark-success")
        page.wait_for_function(
            "document.getElementById('outcome').textContent.includes('marked success')", timeout=WAIT)
        folder = page.inner_text("#folder")
        browser.close()

    episode = read_episode(folder)
    assert episode.tokens == ["MV_UP", "DONE"] and episode.complete
    assert episode.metadata["station"] == "hardware" and episode.metadata["gumi"]["mode"] == "human"
    assert episode.metadata["result"]["success"] is None           # nothing checks the task
    assert episode.metadata["mark"]["success"] is True and episode.success
    # The measured tool (franky-sim's, through libfranka) went 2 cm up.
    up = episode.steps[0]
    moved = np.subtract(up["ee_pose_after"][:3], up["ee_pose"][:3])
    assert np.allclose(moved, [0.0, 0.0, 0.02], atol=0.004)
    assert all(episode.frame_path(s, v).is_file() for s in episode.steps for v in episode.views)


def _connects(scenario_file) -> bool:
    """Can another client take the robot now? (It serves one at a time.)"""
    scenario = load_scenario(scenario_file)
    arm = FrankaArm(scenario, scenario.arms[0], scenario.arms[0].driver)
    try:
        arm.connect()
    except DriverFault:
        return False
    arm.close()
    return True


def test_the_robot_stays_connected_across_episodes_and_ctrl_c_closes_it(scenario_file, tmp_path):
    """Confirmed at the prompt, on the connection GUMI then keeps."""
    out = tmp_path / "gumi"
    with running_gumi(out, "--scenario", str(scenario_file), answer="yes\n") as (url, lines):
        assert any("franka: tool xyz" in line for line in lines)     # shown before the question
        first = httpx.post(url + "api/step", json={"command": "q"}, timeout=120).json()
        assert first["step"] == 1 and first["history"][0]["status"] == "ok"
        second = httpx.post(url + "api/episode", json={"action": "new"}, timeout=120).json()
        assert second["step"] == 0 and second["episode"] != first["episode"] and second["running"]
        assert not _connects(scenario_file)          # GUMI still holds the robot between episodes
        moved = httpx.post(url + "api/step", json={"command": "e"}, timeout=120).json()
        assert moved["history"][0]["token"] == "MV_DOWN"
    assert _connects(scenario_file)                  # Ctrl-C let it go
    # The first was closed when the person started another, the second by Ctrl-C.
    for state, tokens in ((first, ["MV_UP"]), (moved, ["MV_DOWN"])):
        episode = read_episode(state["episode"])
        assert episode.status == "interrupted" and episode.tokens == tokens


def test_gumi_refuses_what_a_hardware_rig_cannot_do(scenario_file, tmp_path):
    def gumi(*args, stdin=""):
        return subprocess.run([sys.executable, "-m", "showharness_drake.cli", "gumi", "--port", "0",
                               "--scenario", str(scenario_file), "--out", str(tmp_path / "g"), *args],
                              input=stdin, capture_output=True, text=True, timeout=120)
    fast = gumi("--rate", "3", "--yes")
    assert fast.returncode == 2 and "wall-clock pace" in fast.stderr
    oracle = gumi("--policy", "oracle", "--yes")
    assert oracle.returncode == 2 and "object poses" in oracle.stderr
    varied = gumi("--condition", "lighting", "--yes")
    assert varied.returncode == 2 and "--condition lighting" in varied.stderr
    declined = gumi(stdin="no\n")                      # the prompt, answered no
    assert declined.returncode == 1 and "nothing moved" in declined.stderr
    assert "franka: tool xyz" in declined.stdout       # it showed where the arm is
    assert not (tmp_path / "g").exists()


def test_a_second_ctrl_c_waits_until_the_robot_and_the_folder_are_closed(scenario_file, tmp_path):
    out = tmp_path / "gumi"
    proc = subprocess.Popen([sys.executable, "-m", "showharness_drake.cli", "gumi", "--port", "0",
                             "--out", str(out), "--scenario", str(scenario_file), "--yes"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        url = None
        for line in proc.stdout:
            if "GUMI: open" in line:
                url = line.split("GUMI: open ")[1].split()[0]
                break
        assert url, "gumi did not start"
        state = httpx.post(url + "api/step", json={"command": "q"}, timeout=120).json()
        assert state["history"][0]["status"] == "ok"
        proc.send_signal(signal.SIGINT)
        time.sleep(0.05)
        proc.send_signal(signal.SIGINT)            # impatient: while it holds and closes
        rest, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # 130, as for one Ctrl-C: the second came during the cleanup, which finished
    # first; killed by SIGINT: it came once the cleanup was done, while Python was exiting.
    assert proc.returncode in (130, -signal.SIGINT), rest
    assert "GUMI stopped" in rest
    assert read_episode(state["episode"]).status == "interrupted"
    assert _connects(scenario_file)                  # the robot was let go

