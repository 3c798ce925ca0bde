"""The progress of a run (eval, dataset collect) on stderr. On a terminal, one
line through tqdm with a bar, redrawn as each trial finishes and at most once a
second in between:

    eval 12/40 trials  9 successes  1 errors  elapsed 3:10  ETA 7:24  |#####     |

Off a terminal (a log, CI) one whole line per finished trial instead, naming it
and its outcome, and no redraws:

    eval 12/40 trials  block_to_plate [default]  oracle  success in 33 steps  9 successes  1 errors  elapsed 3:10  ETA 7:24
"""

from __future__ import annotations

import sys
import time

from tqdm import tqdm

from showharness_drake.progress_bar import clock as _clock
from showharness_drake.progress_bar import is_terminal


def outcome(row: dict) -> str:
    """A finished trial's outcome in a few words."""
    if row.get("reason") == "error":
        return f"error ({row.get('error_kind') or 'harness'})"
    steps = row.get("steps")
    steps = "" if steps is None else f" in {steps} step{'s' if steps != 1 else ''}"
    return f"{'success' if row.get('success') else row.get('reason') or 'failure'}{steps}"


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
        self._log = stream if enabled and not is_terminal(stream) else None
        self._label, self._noun = label, noun
        self._line = _Line(
            total=total, initial=done, file=stream, disable=not enabled or self._log is not None,
            leave=True, miniters=1, smoothing=0, mininterval=0, delay=0, dynamic_ncols=False,
            ncols=None, bar_format=(f"{label} {{n}}/{{total}} {noun}  {{successes}} successes"
                                    f"{{errors}}  elapsed {{clock}}  ETA {{eta_clock}}  {{bar:24}}"),
            successes=successes)

    def add(self, row: dict) -> None:
        self.done += 1
        self.ran += 1
        self._line.successes += bool(row.get("success"))
        self._line.errors += row.get("reason") == "error"
        self._line.update(1)
        self._last = time.perf_counter()
        if self._log is not None:
            self._write_trial(row)

    def _write_trial(self, row: dict) -> None:
        # The disabled tqdm line still counts (its fields above), but draws nothing.
        line, elapsed = self._line, self.elapsed()
        errors = f"  {line.errors} errors" if line.errors else ""
        eta = _clock(elapsed / self.ran * (self.total - self.done))
        try:
            print(f"{self._label} {self.done}/{self.total} {self._noun}  {row.get('task')} "
                  f"[{row.get('condition')}]  {row.get('policy')}  {outcome(row)}  "
                  f"{line.successes} successes{errors}  elapsed {_clock(elapsed)}  ETA {eta}",
                  file=self._log, flush=True)
        except (OSError, ValueError):      # the log went away; the run goes on
            pass

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def show(self) -> None:
        """Between rows: the clocks, at most once a second (on a terminal)."""
        if self._log is not None:
            return
        now = time.perf_counter()
        if now - self._last >= 1.0:
            self._last = now
            self._line.refresh()

    def finish(self) -> None:
        self._line.close()
