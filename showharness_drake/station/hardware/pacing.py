"""The pace of a hardware episode: the time of its slowest device.

A real arm keeps real time, and the episode's loop advances one station
period per period of wall time. A simulated peer may not: franky-sim steps
its physics 1 ms at a time and, on a loaded machine, manages 0.3-0.8 of
real time. Paced by the wall, every unit would then get less of the peer's
motion than its time budget says (a 4 s budget over 1.5 s of the arm's
time): units time out for no fault of theirs. Paced by the devices' own
clocks (ArmDriver.clock), the decision's budgets, settle checks and horizon
count the arm's time. Never faster than the wall: a clock that runs ahead,
or none, leaves the pace at real time.
"""

from __future__ import annotations

import time

# A device clock that stands still (a lost connection, a process held) is
# waited for this long per period at most: its driver's own watch faults it,
# and the loop must get back to see that fault.
MAX_WAIT = 0.5          # s of wall time
POLL = 0.002            # s between readings of the clocks while waiting


class DeviceClock:
    """Seconds since `reset()` on the slowest clock: the wall's, or any
    driver's that reports one."""

    def __init__(self, drivers):
        self._drivers = list(drivers)
        self.reset()

    def reset(self) -> None:
        self._wall = time.perf_counter()
        self._starts = [driver.clock() for driver in self._drivers]

    def now(self) -> float:
        elapsed = time.perf_counter() - self._wall
        for driver, start in zip(self._drivers, self._starts):
            if start is not None and (current := driver.clock()) is not None:
                elapsed = min(elapsed, current - start)
        return elapsed

    def wait_until(self, due: float) -> None:
        """Return once `now()` reaches `due`, or MAX_WAIT of wall time past
        the point the wall alone would have reached it."""
        ahead = due - self.now()
        if ahead <= 0:
            return
        time.sleep(ahead)                    # no device clock runs faster than the wall here
        give_up = time.perf_counter() + MAX_WAIT
        while self.now() < due and time.perf_counter() < give_up:
            time.sleep(POLL)
