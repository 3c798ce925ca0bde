"""The progress line of a run (eval, dataset collect), through tqdm on stderr:

    eval 12/40 trials  9 successes  1 errors  elapsed 3:10  ETA 7:24

A bar follows on a terminal. It is redrawn as each trial finishes and at most
once a second in between; off a terminal tqdm writes the same updates, each
after a carriage return, as the line before it did.
"""

from __future__ import annotations

import sys
import time

from tqdm import tqdm


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:d}:{s:02d}"


class _Line(tqdm):
    """tqdm with the run's successes, errors and clocks as fields of its format
    (the ETA from the trials this invocation ran, "--" before the first)."""

    monitor_interval = 0        # no monitor thread: the line is redrawn on every event

    def __init__(self, *args, successes: int = 0, **kwargs):
        self.successes, self.errors = successes, 0     # before tqdm's first draw
        super().__init__(*args, **kwargs)

    @property
    def format_dict(self):
        d = super().format_dict
        ran, left = d["n"] - d["initial"], d["total"] - d["n"]
        return {**d, "successes": self.successes,
                "errors": f"  {self.errors} errors" if self.errors else "",
                "clock": _clock(d["elapsed"]),
                "eta_clock": _clock(d["elapsed"] / ran * left) if ran else "--"}


class Progress:
    """The trials of a run: `done` of `total` at the start (reused from before),
    `ran` by this invocation."""

    def __init__(self, total: int, done: int, successes: int, enabled: bool, stream=None,
                 label: str = "eval", noun: str = "trials"):
        self.total, self.done, self.ran = total, done, 0
        self.start = time.perf_counter()
        self._last = 0.0
        stream = stream or sys.stderr
        bar = "  {bar:24}" if getattr(stream, "isatty", lambda: False)() else ""
        self._line = _Line(
            total=total, initial=done, file=stream, disable=not enabled, leave=True, miniters=1,
            smoothing=0, mininterval=0, delay=0, dynamic_ncols=False, ncols=None,
            bar_format=(f"{label} {{n}}/{{total}} {noun}  {{successes}} successes{{errors}}  "
                        f"elapsed {{clock}}  ETA {{eta_clock}}{bar}"), successes=successes)

    def add(self, row: dict) -> None:
        self.done += 1
        self.ran += 1
        self._line.successes += bool(row.get("success"))
        self._line.errors += row.get("reason") == "error"
        self._line.update(1)
        self._last = time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def show(self) -> None:
        """Between rows: the clocks, at most once a second."""
        now = time.perf_counter()
        if now - self._last >= 1.0:
            self._last = now
            self._line.refresh()

    def finish(self) -> None:
        self._line.close()
