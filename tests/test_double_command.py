"""`showharness double`: the simulated peers as a command of their own, in a
process of their own, and `showharness run` against them from another (the
rehearsal of docs/hardware.md). The Piper double talks over UDP multicast
groups of this machine (group_bus.py); each test takes groups of its own."""

import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from showharness_drake import cli
from showharness_drake.data.episodes import read_episode

REPO = Path(__file__).resolve().parents[1]


def _groups(count: int) -> list[str]:
    base = f"239.{random.randint(1, 250)}.{random.randint(1, 250)}"
    return [f"{base}.{10 + i}" for i in range(count)]


class Double:
    """`showharness double ...` as a child process, read until its next steps."""

    def __init__(self, args: list[str], cwd: Path, start_timeout: float = 60.0):
        self.process = subprocess.Popen(
            [sys.executable, "-m", "showharness_drake.cli", "double", *args], cwd=cwd,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines = []
        deadline = time.monotonic() + start_timeout
        while not any(line.startswith("Ctrl-C stops") for line in self.lines):
            line = self.process.stdout.readline()
            if not line and self.process.poll() is not None or time.monotonic() > deadline:
                self.stop()
                pytest.fail("the double did not start:\n" + "".join(self.lines))
            self.lines.append(line)

    def next_commands(self) -> list[list[str]]:
        return [line.split()[1:] for line in self.lines if line.startswith("  showharness ")]

    def stop(self) -> tuple[int, str]:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        rest, _ = self.process.communicate(timeout=30)
        return self.process.returncode, rest


@pytest.mark.slow
@pytest.mark.parametrize("rig", [False, True], ids=["single_arm", "rig"])
def test_run_completes_a_scripted_episode_on_the_piper_double_command(tmp_path, monkeypatch, rig):
    groups = _groups(2 if rig else 1)
    double = Double(["piper", *(["--rig"] if rig else []), "--channels", *groups,
                     "--out", "rehearsal"], cwd=tmp_path)
    try:
        dry, scripted = double.next_commands()
        assert dry[:2] == ["run", "--scenario"] and "--dry-run" in dry
        # The printed lines as typed, from the double's folder (the path is relative to it).
        monkeypatch.chdir(tmp_path)
        assert cli.main(scripted + ["--out", "episode"]) == 0
    finally:
        code, rest = double.stop()
    assert code == 0 and "piper double stopped" in rest
    rows = read_episode(tmp_path / "episode").steps
    arms = ["left", "right"] if rig else ["piper"]
    for arm in arms:
        mine = [r for r in rows if r["arm"] == arm]
        assert [r["token"] for r in mine] == ["MV_UP", "MV_FWD", "GRASP", "DONE"]
        assert not any(r["timed_out"] for r in mine[:3])
        # Up and forward 2 cm each, as the double's own kinematics measured it.
        moved = np.subtract(mine[1]["ee_pose_after"][:3], mine[0]["ee_pose"][:3])
        assert np.allclose(moved, [-0.02, 0.0, 0.02], atol=0.003), arm


def test_the_piper_double_refuses_a_channel_count_or_group_that_cannot_work(tmp_path, capsys):
    assert cli.main(["double", "piper", "--rig", "--channels", "239.1.2.3",
                     "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == (
        "error: --channels: agilex_dual_hardware has 2 arm(s) (left, right), got 1 group(s)")
    assert cli.main(["double", "piper", "--channels", "10.0.0.1", "--out", str(tmp_path)]) == 2
    assert "not a multicast group" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())       # nothing written


def test_a_group_bus_hears_its_own_group_only():
    """The two arms of a rig on two groups: python-can's plain udp_multicast
    would hand each the other's frames (one port, every joined group)."""
    import can

    from showharness_drake.station.hardware.doubles import group_bus
    group_bus.register()
    mine, other = _groups(2)
    buses = [can.Bus(interface=group_bus.INTERFACE, channel=g) for g in (mine, other, mine)]
    try:
        buses[0].send(can.Message(arbitration_id=0x2A1, data=[1, 2], is_extended_id=False))
        heard = buses[2].recv(timeout=1.0)
        assert heard is not None and heard.arbitration_id == 0x2A1
        assert buses[1].recv(timeout=0.3) is None
    finally:
        for bus in buses:
            bus.shutdown()


@pytest.mark.slow
def test_run_completes_a_scripted_episode_on_the_franka_double_command(tmp_path, monkeypatch):
    pytest.importorskip("franky_sim")
    from franky_sim_helpers import free_loopback
    host = free_loopback()
    double = Double(["franka", "--host", host, "--out", "rehearsal"], cwd=tmp_path)
    try:
        assert f"franky-sim listening on {host}:1337\n" in double.lines
        _, scripted = double.next_commands()
        monkeypatch.chdir(tmp_path)
        assert cli.main(scripted + ["--out", "episode"]) == 0
    finally:
        code, rest = double.stop()
    assert code == 0 and "franky-sim stopped" in rest
    rows = read_episode(tmp_path / "episode").steps
    assert [r["token"] for r in rows] == ["MV_UP", "MV_FWD", "GRASP", "DONE"]
    assert not any(r["timed_out"] for r in rows[:2])
    # franky-sim is gone: nothing listens on its address any more.
    import socket
    with socket.socket() as s:
        assert s.connect_ex((host, 1337)) != 0
