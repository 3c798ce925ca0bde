"""One path for every way a run is told to stop.

Ctrl-C (SIGINT), SIGTERM (`timeout`, `docker stop`, a batch scheduler) and
SIGHUP (the terminal closed) all raise `Interrupted`, a KeyboardInterrupt, so
the cleanup written once for Ctrl-C (the recorder closes the video and marks
the episode `interrupted`, eval stops its workers and says how to resume)
runs for all three. The command then exits with 128 + the signal number, as a
shell reports a process the signal killed.

`held()` defers a stop signal across a few lines that must not be cut short
(a row being appended, the episode folder being finalized); the signal is
raised when the block ends.
"""

from __future__ import annotations

import contextlib
import signal
import threading

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Interrupted(KeyboardInterrupt):
    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(f"stopped by {signal.Signals(signum).name}")


def exit_status(interrupt: KeyboardInterrupt) -> int:
    """128 + the signal number; a bare KeyboardInterrupt counts as SIGINT."""
    return 128 + getattr(interrupt, "signum", signal.SIGINT)


_held = 0
_pending: list[int] = []
_lock = threading.Lock()


def _on_signal(signum, frame):
    if _held:
        _pending.append(signum)
        return
    raise Interrupted(signum)


@contextlib.contextmanager
def stop_signals_interrupt():
    """While the block runs, every stop signal raises Interrupted (main thread only)."""
    previous = {s: signal.signal(s, _on_signal) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


@contextlib.contextmanager
def held():
    """Defer stop signals until the block ends (then raise the first one).
    Another thread (GUMI's, closing a rig's devices) hands a deferred signal
    back to the main thread, whose cleanup it is meant for."""
    global _held
    with _lock:
        _held += 1
    try:
        yield
    finally:
        with _lock:
            _held -= 1
            signum = _pending[0] if not _held and _pending else None
            if signum is not None:
                _pending.clear()
    if signum is not None:
        if threading.current_thread() is threading.main_thread():
            raise Interrupted(signum)
        signal.raise_signal(signum)
