"""Run `showharness gumi` as a real process on 127.0.0.1 and stop it with
Ctrl-C (SIGINT), as a person would (or with another signal)."""

from __future__ import annotations

import contextlib
import signal
from pathlib import Path

from serving import cli_server

CHROMIUM = "/usr/lib/chromium/chromium"


@contextlib.contextmanager
def running_gumi(out: Path, *args: str, startup_timeout: float = 120.0, answer: str | None = None):
    """Yields (url, lines): the URL it printed and its output so far.
    `answer`: typed at its prompt (a hardware rig's confirmation)."""
    with gumi_process(out, *args, startup_timeout=startup_timeout, answer=answer) as (url, lines, _):
        yield url, lines


@contextlib.contextmanager
def gumi_process(out: Path, *args: str, startup_timeout: float = 120.0, answer: str | None = None,
                 stop: int = signal.SIGINT, status: int | None = None):
    """running_gumi, also yielding the process; stopped with signal `stop`
    (unless it ended already), it must exit with `status` (default 128 + the
    signal: 130 for Ctrl-C, as every command)."""
    with cli_server(["gumi", "--port", "0", "--out", str(out), *args], "GUMI: open",
                    startup_timeout=startup_timeout, answer=answer, stop=stop,
                    status=128 + stop if status is None else status) as served:
        yield served


def launch_chromium(playwright):
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True,
                                      args=["--no-sandbox"])
