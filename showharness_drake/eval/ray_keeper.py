"""A Ray this driver started goes when the driver goes, even by SIGKILL.

ray.init() without an address starts a Ray of this machine: the GCS and the
raylet are the driver's children and die with it (Ray gives them a parent-
death signal), but the raylet's own children do not: its dashboard and
runtime-env agents notice the raylet's death within seconds, then spend 60 s
trying to tell the dead GCS about it (Ray 2.61), and the workers may hold a
simulation each until they notice.

So the driver starts this keeper first, a small process of its own session
(Ctrl-C to the terminal does not reach it) that reads the driver's process
tree from /proc every KEEP_PERIOD_S. When the driver is gone, every process
that was below it, still the same process (pid and start time), gets SIGTERM
(a trial's worker closes its episode) and, GRACE_S later, SIGKILL. On an
orderly end the driver shuts Ray down and then kills the keeper. A cluster
the user started (--address) is not the driver's tree: no keeper for it.

Standard library only: it is run as a script, not imported with the package.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

KEEP_PERIOD_S = 0.25
GRACE_S = 3.0


def start() -> subprocess.Popen:
    """The keeper of this process's tree (call it before ray.init)."""
    # No inherited stdout/stderr: a pipe the driver writes to (`| tee`) ends with the driver.
    return subprocess.Popen([sys.executable, "-S", os.path.abspath(__file__), str(os.getpid())],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


def stop(keeper: subprocess.Popen | None) -> None:
    if keeper is not None and keeper.poll() is None:
        keeper.kill()
        keeper.wait()


def _start_time(pid: int) -> str | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rpartition(")")[2].split()
    except OSError:
        return None
    return None if fields[0] in ("Z", "X") else fields[19]   # field 22: start time


def _children(pid: int) -> list[int]:
    found = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                found += [int(c) for c in f.read().split()]
    except OSError:
        pass
    return found


def _tree(root: int) -> dict[int, str]:
    """pid -> start time of every live process below `root` (not the keeper)."""
    tree, todo = {}, _children(root)
    while todo:
        pid = todo.pop()
        started = _start_time(pid)
        if pid != os.getpid() and pid not in tree and started is not None:
            tree[pid] = started
            todo += _children(pid)
    return tree


def _signal_all(known: dict[int, str], signum: int) -> dict[int, str]:
    """Send `signum` to each process of `known` that is still itself; those."""
    alive = {}
    for pid, started in known.items():
        if _start_time(pid) == started:
            alive[pid] = started
            for child in _children(pid):         # started since the last look
                if child not in known and (child_started := _start_time(child)) is not None:
                    alive[child] = child_started
    for pid in alive:
        try:
            os.kill(pid, signum)
        except OSError:
            pass
    return alive


def keep(driver: int) -> None:
    known: dict[int, str] = {}
    while os.getppid() == driver:
        known.update(_tree(driver))
        known = {pid: t for pid, t in known.items() if _start_time(pid) == t}
        time.sleep(KEEP_PERIOD_S)
    alive = _signal_all(known, signal.SIGTERM)
    deadline = time.monotonic() + GRACE_S
    while alive and time.monotonic() < deadline:
        time.sleep(0.1)
        alive = {pid: t for pid, t in alive.items() if _start_time(pid) == t}
    _signal_all(alive, signal.SIGKILL)


if __name__ == "__main__":
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, signal.SIG_IGN)     # only the driver's end ends the keeper
    keep(int(sys.argv[1]))
