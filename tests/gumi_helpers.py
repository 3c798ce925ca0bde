"""Run `showharness gumi` as a real process on 127.0.0.1 and stop it with
Ctrl-C (SIGINT), as a person would (or with another signal)."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

CHROMIUM = "/usr/lib/chromium/chromium"


@contextlib.contextmanager
def running_gumi(out: Path, *args: str, startup_timeout: float = 120.0, answer: str | None = None):
    """Yields (url, lines): the URL it printed and its output so far.
    `answer`: typed at its prompt (a hardware rig's confirmation)."""
    with gumi_process(out, *args, startup_timeout=startup_timeout, answer=answer) as (url, lines, _):
        yield url, lines


@contextlib.contextmanager
def gumi_process(out: Path, *args: str, startup_timeout: float = 120.0, answer: str | None = None,
                 stop: int = signal.SIGINT, status: int = 0):
    """running_gumi, also yielding the process; stopped with signal `stop`
    (unless it ended already), it must exit with `status`."""
    command = [sys.executable, "-m", "showharness_drake.cli", "gumi", "--port", "0",
               "--out", str(out), *args]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.PIPE if answer is not None else None,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    if answer is not None:
        proc.stdin.write(answer)
        proc.stdin.close()
    lines: list[str] = []
    ready = threading.Event()

    def read():
        for line in proc.stdout:
            lines.append(line)
            if "GUMI: open" in line:
                ready.set()
        ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        if not ready.wait(startup_timeout) or proc.poll() is not None:
            raise RuntimeError("gumi did not start:\n" + "".join(lines))
        url = re.search(r"GUMI: open (\S+)", "".join(lines)).group(1)
        yield url, lines, proc
    finally:
        if proc.poll() is None:
            proc.send_signal(stop)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        reader.join(5)
    assert proc.returncode == status, "gumi exited with %s:\n%s" % (proc.returncode, "".join(lines))


def launch_chromium(playwright):
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True,
                                      args=["--no-sandbox"])
