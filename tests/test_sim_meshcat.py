"""`sim --meshcat` keeps the 3D view open after the episode until Ctrl-C,
then exits with the episode's own code. A real `showharness sim` process and
Drake's Meshcat server on this machine."""

import os
import re
import signal
import subprocess
import sys
import threading
import time

import httpx
import pytest


@pytest.mark.slow
def test_the_meshcat_view_stays_open_after_the_episode_until_ctrl_c(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "showharness_drake.cli", "sim", "--policy", "scripted",
         "--tokens", "MV_UP", "DONE", "--meshcat", "--out", str(tmp_path / "ep")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    lines, open_line = [], threading.Event()

    def read():
        for line in proc.stdout:
            lines.append(line)
            if "stays open" in line:
                open_line.set()
        open_line.set()                                  # it ended without saying so
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert open_line.wait(180) and proc.poll() is None, "".join(lines)
        assert any(line.startswith("success=False steps=2") for line in lines), "".join(lines)
        url = re.search(r"stays open at (\S+);", "".join(lines)).group(1)
        time.sleep(1.0)
        assert proc.poll() is None                       # the episode is over; the view is up
        assert httpx.get(url, timeout=10).status_code == 200
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(60)
        reader.join(5)
    assert proc.returncode == 1, "".join(lines)          # the episode's code: the task was not done
