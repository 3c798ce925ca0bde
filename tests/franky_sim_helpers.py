"""What the hardware-station tests share: a franky-sim server on a loopback
address of its own, and frames for the scenario's cameras.

franky-sim (PyPI) simulates an FR3 and speaks libfranka's protocol on TCP
1337/1338 of the address it binds; each server gets its own 127.x.y.z, so
tests (and parallel runs) never meet on one port.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from showharness_drake.paths import DIAGRAMS_DIR
from showharness_drake.scenario import Scenario, load_scenario


FRANKY_SIM_SCENARIO = DIAGRAMS_DIR / "franka_hardware_franky_sim.yaml"
FRANKY_SIM = Path(sys.executable).with_name("franky-sim")


def free_loopback() -> str:
    """A 127.x.y.z address whose robot port nobody listens on."""
    for _ in range(50):
        host = f"127.{random.randint(1, 250)}.{random.randint(1, 250)}.{random.randint(2, 250)}"
        with socket.socket() as s:
            if s.connect_ex((host, 1337)) != 0:
                return host
    raise RuntimeError("no free loopback address for franky-sim")


class FrankySim:
    """A franky-sim server in its own process (so killing it is a real
    lost connection), bound to `host`."""

    def __init__(self, log_dir: Path):
        self.host = free_loopback()
        self._log = open(log_dir / f"franky_sim_{self.host}.log", "w")
        self.process = subprocess.Popen(
            [str(FRANKY_SIM), "--simulator", "mujoco", "--hostname", self.host],
            stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"franky-sim exited: {Path(self._log.name).read_text()}")
            with socket.socket() as s:
                if s.connect_ex((self.host, 1337)) == 0:
                    return
            time.sleep(0.2)
        self.kill()
        raise RuntimeError("franky-sim did not start listening within 60 s")

    def kill(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait(10)
        self._log.close()


def write_frames(folder: Path, colour: tuple[int, int, int], size=(256, 256), count=3) -> list[np.ndarray]:
    """PNG frames with a distinct pattern each (RGB), as a camera would see them."""
    folder.mkdir(parents=True, exist_ok=True)
    frames = []
    for i in range(count):
        rgb = np.zeros((size[1], size[0], 3), np.uint8)
        rgb[:] = colour
        rgb[10 + 20 * i: 30 + 20 * i, 10:40] = 255
        cv2.imwrite(str(folder / f"{i:04d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        frames.append(rgb)
    return frames


def franky_sim_scenario(host: str, frames_root: Path, **decision) -> Scenario:
    """The franky-sim hardware scenario against `host`, its cameras reading
    frames written under `frames_root` through the ImageFolder camera."""
    scenario = load_scenario(FRANKY_SIM_SCENARIO)
    arm = scenario.arms[0]
    arm = dataclasses.replace(arm, driver=dataclasses.replace(arm.driver, host=host))
    cameras = {}
    for i, camera in enumerate(scenario.cameras):
        folder = frames_root / camera.name
        if not folder.exists():
            write_frames(folder, ((60, 120, 200), (200, 120, 60))[i % 2], (camera.width, camera.height))
        cameras[camera.name] = dataclasses.replace(scenario.camera_drivers[camera.name], folder=str(folder))
    scenario = dataclasses.replace(scenario, arms=[arm], camera_drivers=cameras,
                                   decision=dataclasses.replace(scenario.decision, **decision))
    return scenario


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """One franky-sim server per test module (import this fixture by name)."""
    with franky_sim(tmp_path_factory.mktemp("franky_sim")) as server:
        yield server


@contextlib.contextmanager
def franky_sim(log_dir: Path):
    sim = FrankySim(log_dir)
    try:
        yield sim
    finally:
        sim.kill()


def write_franky_sim_scenario(scenario, path) -> None:
    """The franky-sim scenario file with this test's host and frame folders."""
    text = FRANKY_SIM_SCENARIO.read_text().replace("host: 127.0.0.1", f"host: {scenario.arms[0].driver.host}")
    for name, camera in scenario.camera_drivers.items():
        text = text.replace(f"folder: frames/{name}", f"folder: {camera.folder}")
    path.write_text(text)
