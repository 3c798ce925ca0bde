"""The per-endpoint cap across the machines of a Ray cluster (--engine ray).

On one machine a slot is a flock on one of `cap` files (endpoints.py), but a
cluster's nodes share no such folder. Under the Ray engine one actor, a
ledger started by the driver for the run and found by name from every
worker, hands the slots out instead. A slot is a lease: its holder renews it
while the call runs and gives it back when the call ends; a worker killed in
the middle of a call stops renewing, and its slot is free again one lease
later. Ray is imported only when a worker is told the ledger's name.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import uuid

LEDGER_ENV = "SHOWHARNESS_ENDPOINT_LEDGER"      # the ledger actor's name, set on the workers
LEASE_ENV = "SHOWHARNESS_ENDPOINT_LEASE_S"
DEFAULT_LEASE_S = 30.0       # a dead holder's slot comes back after this long

log = logging.getLogger(__name__)


class SlotLedger:
    """Who holds which slot of each endpoint, until when (the actor's state;
    a plain class, so it can be tested without Ray)."""

    def __init__(self, clock=time.monotonic):
        self._clock = clock
        self._leases: dict[str, dict[int, tuple[str, float]]] = {}   # url -> index -> (holder, expiry)

    def acquire(self, url: str, cap: int, holder: str, lease_s: float) -> int | None:
        """A free slot of `url` for `holder` (its index), or None when all `cap` are held."""
        held = self._live(url)
        for index in range(cap):
            if index not in held:
                held[index] = (holder, self._clock() + lease_s)
                return index
        return None

    def renew(self, url: str, indices: list[int], holder: str, lease_s: float) -> list[int]:
        """Extend `holder`'s leases; the indices it no longer holds (they expired)."""
        held, lost = self._live(url), []
        for index in indices:
            if held.get(index, ("",))[0] == holder:
                held[index] = (holder, self._clock() + lease_s)
            else:
                lost.append(index)
        return lost

    def release(self, url: str, index: int, holder: str) -> None:
        held = self._leases.get(url, {})
        if held.get(index, ("",))[0] == holder:
            del held[index]

    def in_use(self, url: str) -> int:
        return len(self._live(url))

    def _live(self, url: str) -> dict[int, tuple[str, float]]:
        held = self._leases.setdefault(url, {})
        now = self._clock()
        for index in [i for i, (_, expiry) in held.items() if expiry <= now]:
            del held[index]
        return held


def start_ledger(ray):
    """The driver's side: a ledger actor for one run, on the driver's node (a
    node lost with it would lose the run's slots). (name, handle); kill it with ray.kill."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
    name = f"showharness-endpoint-ledger-{uuid.uuid4().hex[:12]}"
    here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=False)
    actor = ray.remote(num_cpus=0, max_restarts=0)(SlotLedger).options(
        name=name, scheduling_strategy=here).remote()
    ray.get(actor.in_use.remote(""))        # up before any worker looks for it
    return name, actor


class ClusterSlots:
    """A worker process's side of the ledger: `try_slot(url, cap)` as _Endpoint's."""

    def __init__(self, name: str):
        import ray
        self._ray, self.name = ray, name
        self._ledger = ray.get_actor(name)
        self._holder = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self.lease_s = float(os.environ.get(LEASE_ENV) or DEFAULT_LEASE_S)
        self._held: set[tuple[str, int]] = set()
        self._lock = threading.Lock()
        self._renewer: threading.Thread | None = None

    def try_slot(self, url: str, cap: int):
        """A held slot (a context manager that gives it back), or None when all are taken."""
        index = self._ray.get(self._ledger.acquire.remote(url, cap, self._holder, self.lease_s))
        if index is None:
            return None
        with self._lock:
            self._held.add((url, index))
            if self._renewer is None:
                self._renewer = threading.Thread(target=self._renew, name="endpoint-leases",
                                                 daemon=True)
                self._renewer.start()
        return _Lease(self, url, index)

    def give_back(self, url: str, index: int) -> None:
        with self._lock:
            self._held.discard((url, index))
        try:        # waited for: once the call has ended, every process sees the slot free
            self._ray.get(self._ledger.release.remote(url, index, self._holder))
        except self._ray.exceptions.RayError:
            pass    # the run ended and took its ledger with it

    def _renew(self) -> None:
        while True:
            time.sleep(self.lease_s / 3)
            with self._lock:
                by_url: dict[str, list[int]] = {}
                for url, index in self._held:
                    by_url.setdefault(url, []).append(index)
            for url, indices in by_url.items():
                try:
                    lost = self._ray.get(self._ledger.renew.remote(url, indices, self._holder,
                                                                   self.lease_s))
                except self._ray.exceptions.RayError:
                    return          # the run ended and took its ledger with it
                with self._lock:    # given back meanwhile is not lost
                    lost = [i for i in lost if (url, i) in self._held]
                if lost:    # this process stood still for a whole lease
                    log.warning("endpoint %s: %d slot lease(s) expired before renewal; the cap "
                                "may be passed by that many calls until they end", url, len(lost))


class _Lease:
    def __init__(self, slots: ClusterSlots, url: str, index: int):
        self._slots, self.url, self.index = slots, url, index

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self._slots.give_back(self.url, self.index)


_CLIENTS: dict[str, ClusterSlots] = {}
_CLIENTS_LOCK = threading.Lock()


def cluster_slots() -> ClusterSlots | None:
    """This process's client of the ledger its Ray task was told of, else None (flock)."""
    name = os.environ.get(LEDGER_ENV)
    if not name:
        return None
    with _CLIENTS_LOCK:
        if name not in _CLIENTS:
            _CLIENTS[name] = ClusterSlots(name)
        return _CLIENTS[name]
