"""Listeners the episode session wraps around the recorder: the time spent
writing, the arm-arm collisions of each step, progress without a record."""

from __future__ import annotations

import dataclasses
import time

from showharness_drake.records import EpisodeListener
from showharness_drake.tasks.collisions import ArmCollisionMonitor


class TimedListener(EpisodeListener):
    """Forwards to `inner` and adds up the wall time spent there."""

    def __init__(self, inner: EpisodeListener):
        self.inner = inner
        self.seconds = 0.0

    def _timed(self, call, *args) -> None:
        start = time.perf_counter()
        try:
            call(*args)
        finally:
            self.seconds += time.perf_counter() - start

    def on_decision(self, record, frames) -> None:
        self._timed(self.inner.on_decision, record, frames)

    def on_step_end(self, record) -> None:
        self._timed(self.inner.on_step_end, record)

    def on_episode_end(self, outcome, frames) -> None:
        self._timed(self.inner.on_episode_end, outcome, frames)

    def on_sample(self, time, arms, frames) -> None:
        self._timed(self.inner.on_sample, time, arms, frames)


class CollisionCounter(EpisodeListener):
    """Adds to each step row the arm-arm collisions that began while its unit
    ran (the monitor samples contacts every check period)."""

    def __init__(self, inner: EpisodeListener | None):
        self._inner = inner or EpisodeListener()
        self._monitor = self._context = None
        self._at_decision = 0

    def attach(self, monitor: ArmCollisionMonitor, root_context) -> None:
        self._monitor, self._context = monitor, monitor.GetMyContextFromRoot(root_context)

    def total(self) -> int:
        return self._monitor.tally(self._context).count

    def on_decision(self, record, frames) -> None:
        self._at_decision = self.total()
        self._inner.on_decision(record, frames)

    def on_step_end(self, record) -> None:
        self._inner.on_step_end(dataclasses.replace(
            record, collisions=self.total() - self._at_decision))

    def on_episode_end(self, outcome, frames) -> None:
        self._inner.on_episode_end(outcome, frames)

    def on_sample(self, time, arms, frames) -> None:
        self._inner.on_sample(time, arms, frames)


class ProgressOnly(EpisodeListener):
    """Calls `progress(record)` after every executed unit; records nothing."""

    def __init__(self, progress):
        self._progress = progress

    def on_step_end(self, record) -> None:
        self._progress(record)
