"""Progress of long work on stderr (train, dataset export): a tqdm bar on a
terminal; off one (a log file, CI) plain lines, never a carriage-return redraw:
one every LOG_EVERY_S seconds while the work goes on, and a last one at the end
if any was written (work that ends sooner adds nothing to its output):

    train 40/320 steps  loss=0.1234 epoch=1.25  elapsed 0:30  ETA 3:30
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time

from tqdm import tqdm

LOG_EVERY_S = 10.0


def is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):     # no isatty, or a closed stream
        return False


def clock(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:d}:{s:02d}"


def progress_bar(iterable=None, *, total: int | None = None, desc: str, unit: str,
                 initial: int = 0, stream=None, every_s: float | None = None,
                 enabled: bool = True):
    """A tqdm bar on a terminal, else LogLines; both take update, set_postfix,
    write, close and iterate over `iterable`."""
    stream = stream or sys.stderr
    if is_terminal(stream) or not enabled:
        return tqdm(iterable, total=total, initial=initial, desc=desc, unit=unit, file=stream,
                    dynamic_ncols=True, disable=not enabled)
    return LogLines(iterable, total=total, initial=initial, desc=desc, unit=unit, stream=stream,
                    every_s=LOG_EVERY_S if every_s is None else every_s)


@contextlib.contextmanager
def stage(text: str, stream=None, after_s: float | None = None):
    """Say `text` on `stream` (stderr) once the stage has run `after_s` seconds
    (LOG_EVERY_S): a long stage is announced, a quick one, or one refused at
    once, adds nothing to the output."""
    stream = stream or sys.stderr
    after_s = LOG_EVERY_S if after_s is None else after_s

    def say():
        try:
            print(text, file=stream, flush=True)
        except (OSError, ValueError):
            pass

    if after_s <= 0:
        say()
        yield
        return
    timer = threading.Timer(after_s, say)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


class LogLines:
    """tqdm's calls, written as whole lines every `every_s` seconds."""

    def __init__(self, iterable=None, *, total=None, initial=0, desc="", unit="it", stream=None,
                 every_s=10.0):
        self.iterable, self.desc, self.unit = iterable, desc, unit
        self.total = total if total is not None else (
            len(iterable) if hasattr(iterable, "__len__") else None)
        self.n, self.initial, self.every_s = initial, initial, every_s
        self.stream = stream or sys.stderr
        self.postfix = ""
        self.start = self._last = time.perf_counter()
        self._closed = self._written = False

    def __iter__(self):
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        finally:
            self.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def update(self, n: int = 1) -> None:
        self.n += n
        if time.perf_counter() - self._last >= self.every_s:
            self._line()

    def set_postfix(self, **values) -> None:
        self.postfix = " ".join(f"{k}={v}" for k, v in values.items())

    def write(self, line: str) -> None:
        self._print(line)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self._written:
                self._line()

    def _line(self) -> None:
        now = time.perf_counter()
        self._last, self._written = now, True
        elapsed = now - self.start
        ran = self.n - self.initial
        of = f"/{self.total}" if self.total is not None else ""
        eta = (f"  ETA {clock(elapsed / ran * (self.total - self.n))}"
               if ran and self.total is not None else "")
        postfix = f"  {self.postfix}" if self.postfix else ""
        self._print(f"{self.desc} {self.n}{of} {self.unit}s{postfix}  elapsed {clock(elapsed)}{eta}")

    def _print(self, line: str) -> None:
        try:
            print(line, file=self.stream, flush=True)
        except (OSError, ValueError):     # the log went away; the work goes on
            pass
