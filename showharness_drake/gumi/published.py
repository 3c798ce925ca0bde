"""What the GUMI controller last published, for the web side to read from any
thread: the page's state, one JPEG per view, and the callbacks that run after
each publish. The controller's sim thread is the only writer."""

from __future__ import annotations

import threading
import time


class Published:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._listeners: list = []
        self._state: dict = {}
        self._jpegs: dict[str, bytes] = {}
        self._frame_seq = 0
        self._published = 0.0          # perf_counter() of the last publish

    def subscribe(self, callback) -> None:
        """`callback()` runs on the sim thread after every publish."""
        with self._lock:
            self._listeners.append(callback)

    def unsubscribe(self, callback) -> None:
        with self._lock:
            if callback in self._listeners:
                self._listeners.remove(callback)

    def notify(self) -> None:
        """Tell every subscriber to look again (a page joined or left)."""
        with self._lock:
            listeners = list(self._listeners)
        for callback in listeners:
            callback()

    def snapshot(self) -> tuple[dict, dict[str, bytes]]:
        with self._lock:
            return dict(self._state), dict(self._jpegs)

    def _put(self, state: dict, jpegs: dict[str, bytes]) -> None:
        """Publish a new state (numbered `frame`) and views, then tell the subscribers."""
        with self._lock:
            self._frame_seq += 1
            self._state = dict(state, frame=self._frame_seq)
            self._jpegs = jpegs
            listeners = list(self._listeners)
        self._published = time.perf_counter()
        for callback in listeners:
            callback()
