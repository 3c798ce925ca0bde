"""Tie an eval worker's life to its parent's.

A worker killed with its parent still alive is the parent's business (it
notices and writes an error row); a parent that dies leaves workers nobody
waits for, each holding a simulation (~400 MB). So a worker ends itself:

- on Linux the kernel sends it SIGTERM the moment the parent dies
  (prctl PR_SET_PDEATHSIG), and
- everywhere a watchdog thread checks once a second that the parent is still
  its parent, and sends that SIGTERM itself;

SIGTERM raises SystemExit (after the row or the folder close it came in,
interrupts.held), so the trial in progress closes its episode folder
as `interrupted` (a resume deletes and reruns it); a worker that cannot get
there within `grace_s` (stuck in native code) is ended with os._exit.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

from showharness_drake import interrupts

PR_SET_PDEATHSIG = 1        # <linux/prctl.h>
WATCH_PERIOD_S = 1.0
EXIT_CODE = 128 + signal.SIGTERM


def _terminated(signum, frame):
    if interrupts.deferred(signum):   # a row or the folder's close: delivered when it ends
        return
    # Once: a second SIGTERM (the watchdog's) must not cut the cleanup short.
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise SystemExit(EXIT_CODE)


def _set_parent_death_signal(signum: int) -> None:
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0)
    except (OSError, AttributeError):
        pass    # the watchdog below still ends the worker


def _watch(parent_pid: int, grace_s: float) -> None:
    while os.getppid() == parent_pid:
        time.sleep(WATCH_PERIOD_S)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(grace_s)
    os._exit(EXIT_CODE)


def exit_with_parent(parent_pid: int, grace_s: float = 10.0) -> None:
    """Call first thing in a worker process (main thread)."""
    signal.signal(signal.SIGTERM, _terminated)
    _set_parent_death_signal(signal.SIGTERM)
    # The parent may have died before the line above: the watchdog sees that too.
    threading.Thread(target=_watch, args=(parent_pid, grace_s), name="parent-watchdog",
                     daemon=True).start()
