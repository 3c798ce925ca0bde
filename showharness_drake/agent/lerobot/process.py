"""The policy process: started, spoken to with a deadline per call, killed.

The harness listens on a Unix socket in a fresh private folder, starts
`PYTHON SERVER --checkpoint PATH --socket SOCK [ARGS]` and waits for it to
connect and say `ready` (startup_timeout: lerobot and torch take a while
to import). Each later call must be answered within call_timeout. A process
that exits, hangs past a deadline or answers something that is not the
protocol raises PolicyProcessError naming which, with the tail of its stderr;
the process is then killed, so nothing is left running. close() (the episode
end, Ctrl-C) ends it in any case.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
import time
import weakref
from pathlib import Path

from showharness_drake.agent.lerobot import wire
from showharness_drake.agent.policy import PolicyError

STDERR_TAIL = 1500   # characters of the process's stderr an error quotes


class PolicyProcessError(PolicyError):
    """The policy process crashed, hung past its deadline or broke the protocol."""


class PolicyProcess:
    def __init__(self, python: str, server: str, checkpoint: str, args: list[str] = (),
                 startup_timeout: float = 180.0, call_timeout: float = 10.0):
        self.call_timeout = call_timeout
        self._folder = Path(tempfile.mkdtemp(prefix="shd-policy-"))
        path = str(self._folder / "policy.sock")
        self._stderr = open(self._folder / "stderr.log", "w+b")
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._listener.bind(path)
        self._listener.listen(1)
        self._sock = None
        self._proc = subprocess.Popen(
            [python, server, "--checkpoint", checkpoint, "--socket", path, *args],
            stdin=subprocess.DEVNULL, stdout=self._stderr, stderr=self._stderr)
        # Whatever happens to this object, the process does not outlive it.
        self._finalizer = weakref.finalize(self, _end, self._proc, self._folder)
        try:
            self._connect(startup_timeout)
            self.ready, _ = self._receive(time.monotonic() + startup_timeout, "ready")
        except BaseException:
            self.close()
            raise

    def _connect(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        self._listener.settimeout(0.2)
        while True:
            try:
                self._sock, _ = self._listener.accept()
                return
            except socket.timeout:
                pass
            if self._proc.poll() is not None:
                raise self._failure(f"the policy process exited before it connected "
                                    f"(exit code {self._proc.returncode})")
            if time.monotonic() > deadline:
                raise self._failure(f"the policy process did not connect within {timeout:g} s")

    def call(self, header: dict, blobs: dict | None = None, expect: str = "") -> tuple[dict, dict]:
        """Send one request and return the answer (header, blobs) within the call deadline."""
        if self._sock is None:
            raise PolicyProcessError("the policy process is closed")
        try:
            wire.send_message(self._sock, header, blobs, timeout=self.call_timeout)
        except wire.WireError as e:
            raise self._failure(self._what(e)) from None
        return self._receive(time.monotonic() + self.call_timeout, expect)

    def _receive(self, deadline: float, expect: str) -> tuple[dict, dict]:
        try:
            header, blobs = wire.recv_message(self._sock, deadline)
        except wire.WireError as e:
            raise self._failure(self._what(e)) from None
        kind = header.get("type")
        if kind == "error":
            raise self._failure(f"the policy process failed: {str(header.get('message'))[:500]}")
        if expect and kind != expect:
            raise self._failure(f"the policy process answered {str(header)[:300]}, not a "
                                f"{expect!r} message")
        return header, blobs

    def _what(self, error: wire.WireError) -> str:
        if isinstance(error, wire.WireTimeout):
            return f"the policy process did not answer within {self.call_timeout:g} s (hung or too slow)"
        if isinstance(error, wire.WireClosed):
            try:
                code = self._proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                code = None
            return (f"the policy process closed the connection (exit code {code})"
                    if code is not None else f"the policy process broke the connection ({error})")
        return f"the policy process answered garbage: {error}"

    def _failure(self, what: str) -> PolicyProcessError:
        """The error to raise, the process already ended, with its stderr's tail."""
        self.close(keep_log=True)
        tail = self._stderr_tail()
        return PolicyProcessError(what + (f"; its stderr ends: {tail}" if tail else ""))

    def _stderr_tail(self) -> str:
        try:
            text = (self._folder / "stderr.log").read_bytes()[-STDERR_TAIL:].decode("utf-8", "replace")
        except OSError:
            return ""
        return " | ".join(line for line in text.strip().splitlines() if line.strip())[-STDERR_TAIL:]

    def close(self, keep_log: bool = False) -> None:
        """Ask the process to stop, then end it; idempotent."""
        if self._sock is not None:
            try:
                wire.send_message(self._sock, {"type": "close"}, timeout=0.5)
            except wire.WireError:
                pass
            self._sock.close()
            self._sock = None
        self._listener.close()
        _stop(self._proc)
        if not keep_log:
            self._stderr.close()
            self._finalizer()


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _end(proc: subprocess.Popen, folder: Path) -> None:
    _stop(proc)
    shutil.rmtree(folder, ignore_errors=True)


def check_python(python: str | None) -> str:
    """The policy process's interpreter, or a ValueError saying how to name one."""
    if not python:
        raise ValueError("the lerobot policy runs in a Python that has lerobot (>= 3.12): name it "
                         "with --lerobot-python PATH or SHOWHARNESS_LEROBOT_PYTHON")
    if not (os.path.isfile(python) and os.access(python, os.X_OK)):
        raise ValueError(f"--lerobot-python {python}: no such executable")
    return python
