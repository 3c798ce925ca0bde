"""A `showharness` command that serves a page (gumi, view), run as a real
process on 127.0.0.1 and stopped with a signal as a person would."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import threading


@contextlib.contextmanager
def cli_server(args: list[str], banner: str, *, env: dict | None = None,
               startup_timeout: float = 60.0, answer: str | None = None,
               stop: int = signal.SIGINT, stop_timeout: float = 60.0, status: int = 0):
    """Yields (url, lines, proc) once the command printed `banner URL`.
    `answer`: typed at its prompt. On leaving it is stopped with `stop`
    (unless it ended already) and must exit with `status`."""
    proc = subprocess.Popen([sys.executable, "-m", "showharness_drake.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.PIPE if answer is not None else None,
                            env=dict(env if env is not None else os.environ, PYTHONUNBUFFERED="1"))
    if answer is not None:
        proc.stdin.write(answer)
        proc.stdin.close()
    lines: list[str] = []
    ready = threading.Event()

    def read():
        for line in proc.stdout:
            lines.append(line)
            if banner in line:
                ready.set()
        ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    name = args[0]
    try:
        if not ready.wait(startup_timeout) or proc.poll() is not None:
            raise RuntimeError(f"{name} did not start:\n" + "".join(lines))
        yield re.search(re.escape(banner) + r" (\S+)", "".join(lines)).group(1), lines, proc
    finally:
        if proc.poll() is None:
            proc.send_signal(stop)
            try:
                proc.wait(stop_timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        reader.join(5)
    assert proc.returncode == status, f"{name} exited with {proc.returncode}:\n" + "".join(lines)
