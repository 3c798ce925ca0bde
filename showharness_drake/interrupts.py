"""One path for every way a run is told to stop.

Ctrl-C (SIGINT), SIGTERM (`timeout`, `docker stop`, a batch scheduler) and
SIGHUP (the terminal closed) all raise `Interrupted`, a KeyboardInterrupt, so
the cleanup written once for Ctrl-C (the recorder closes the video and marks
the episode `interrupted`, eval stops its workers and says how to resume)
runs for all three. The command then exits with 128 + the signal number, as a
shell reports a process the signal killed.

Only the first stop signal raises. Once it has, the process is on its way
out and its cleanup must not be cut: every further stop signal, of any kind,
at any moment until the process exits, is counted and nothing else. The hard
way out of a cleanup that hangs: a stop signal FORCE_AFTER_S or more after
the first, outside a `held()` block, ends the process at once (os._exit,
128 + that signal), leaving what was open as a kill would; not for the
commands that drive a rig (stop_signals_interrupt(hard_exit=False)).

`held()` defers a stop signal across a few lines that must not be cut short
(a row being appended, the episode folder being finalized, a rig's devices
closing); the signal is delivered when the block ends. The forced exit waits
for those blocks too. A Ray worker's trial is stopped by
`_thread.interrupt_main()`, not a signal: `keyboard_interrupts_held()` makes
that interrupt wait for held() blocks as well.
"""

from __future__ import annotations

import _thread
import atexit
import contextlib
import os
import signal
import threading
import time

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
# A further stop signal this long after the first ends a cleanup that hangs;
# one sooner (a burst: a double Ctrl-C, `docker stop` after Ctrl-C) waits.
FORCE_AFTER_S = 2.0


class Interrupted(KeyboardInterrupt):
    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(f"stopped by {signal.Signals(signum).name}")


def exit_status(interrupt: KeyboardInterrupt) -> int:
    """128 + the signal number. A bare KeyboardInterrupt is the stop signal
    being handled (Ray's ray.get/wait raise a new one for the Interrupted they
    caught), or else SIGINT."""
    if hasattr(interrupt, "signum"):
        return 128 + interrupt.signum
    return 128 + (_stopping[0] if _stopping is not None else signal.SIGINT)


_held = 0
_pending: list[int] = []
# Reentrant: the signal handler takes it (deferred()) in the main thread, which
# may be holding it in held() at that very moment; a plain Lock would deadlock.
_lock = threading.RLock()
_stopping: tuple[int, float] | None = None   # the stop signal raised, and when
_further = 0                                 # stop signals since then
_force_after: float | None = FORCE_AFTER_S   # None: no hard exit (a rig is driven)
_used = False                                # stop_signals_interrupt ran in this process
# How held() hands a deferred signal back: raised here and now, or (a Ray
# worker, whose main thread blocks SIGINT) tripped for the main thread.
_deliver = signal.raise_signal


def deferred(signum: int) -> bool:
    """Inside a held() block: note `signum` for the block's end and say True.
    For any handler of a stop signal (the eval workers' SIGTERM too)."""
    with _lock:
        if _held:
            _pending.append(signum)
            return True
    return False


def _on_signal(signum, frame):
    global _stopping, _further
    if _stopping is not None:
        _further += 1
        _while_stopping(signum)
        return
    if deferred(signum):
        return
    _stopping = (signum, time.monotonic())
    raise Interrupted(signum)


def _while_stopping(signum: int) -> None:
    first, since = _stopping
    waited = time.monotonic() - since
    name, first_name = signal.Signals(signum).name, signal.Signals(first).name
    if _force_after is not None and waited >= _force_after and not _held:
        _say(f"\n{name} {waited:.0f} s into the stop: exiting now; the episode or trial being "
             "closed is left as after a kill (a resume reruns it)\n")
        os._exit(128 + signum)
    if _further == 1:
        later = (f" (another stop signal from {_force_after:.0f} s on ends it at once)"
                 if _force_after is not None else "")
        _say(f"\n{name}: still stopping after {first_name}; this cleanup is not cut "
             f"short{later}\n")


def _say(text: str) -> None:
    # Not print(): the main thread may be inside a write to sys.stderr, and
    # a buffered stream refuses a reentrant write with an error.
    try:
        os.write(2, text.encode())
    except OSError:
        pass


@atexit.register
def _ignore_while_exiting() -> None:
    # The interpreter puts the default handlers back after the exit functions
    # and then takes its time freeing a simulation: a signal there would kill
    # a process that has already cleaned up and chosen its exit status
    # (stopped, or finished with its result written).
    if _stopping is not None or _used:
        for s in STOP_SIGNALS:
            signal.signal(s, signal.SIG_IGN)


@contextlib.contextmanager
def stop_signals_interrupt(hard_exit: bool = True, then_ignore: bool = False):
    """While the block runs, the first stop signal raises Interrupted (main
    thread only). After a stop the handler stays, and the signals are ignored
    once the exit functions have run: the process is not killed half-way out.
    `hard_exit` False: no stop signal ever cuts the cleanup (a command that
    drives a rig must tell every arm to hold and close its devices).
    `then_ignore`: a block that ends normally leaves the signals ignored, not
    the previous handlers (the CLI: its exit status is chosen, and a signal
    before the exit functions ran would turn it into a traceback)."""
    global _stopping, _further, _force_after, _used
    _stopping, _further, _used = None, 0, True
    _force_after = FORCE_AFTER_S if hard_exit else None
    previous = {s: signal.signal(s, _on_signal) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        if _stopping is None:
            for s, handler in previous.items():
                signal.signal(s, signal.SIG_IGN if then_ignore else handler)


def _held_keyboard_interrupt(signum, frame):
    if deferred(signum):
        return
    raise KeyboardInterrupt


@contextlib.contextmanager
def keyboard_interrupts_held():
    """While the block runs, a KeyboardInterrupt for the main thread that
    goes through SIGINT's Python handler (`_thread.interrupt_main()`, which
    is how a Ray worker's trial is stopped: eval/ray_engine.py) waits for a
    held() block to end, as the command's own handler makes a signal wait.
    Python's default handler raises at once, inside a row or the video's
    encode and mux, and leaves the folder `write_error` or `running`. The
    deferred interrupt is tripped again, not raised as a signal: a Ray worker
    blocks SIGINT, which would keep it pending for ever. Main thread only;
    the previous handler is put back after."""
    global _deliver
    previous = signal.signal(signal.SIGINT, _held_keyboard_interrupt)
    _deliver = _thread.interrupt_main
    try:
        yield
    finally:
        _deliver = signal.raise_signal
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def held():
    """Defer stop signals until the block ends, then deliver the first one to
    this process's own handler (in the main thread, whose cleanup it is meant
    for, also when another thread held it: GUMI's, closing a rig's devices)."""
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
        _deliver(signum)
