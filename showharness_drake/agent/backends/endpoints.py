"""Several base URLs for one backend (replicas of one model server), and a cap
on the calls in flight at each.

A profile's base_url may list several URLs separated by commas; every call
(each attempt of it) goes to the endpoint with the fewest calls in flight
from this process that has a free slot. The cap, max_concurrent_calls per
endpoint, holds across the threads and processes of one machine: a slot is an
exclusive flock(2) on one of `cap` files in a folder named after the URL
under the temporary directory, so the local engine's workers share it. A
process killed mid-call releases its slot with its file descriptors. Under
the Ray engine the slots come from the run's ledger actor instead
(cluster_slots.py), so the cap holds across the machines of the cluster.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import random
import tempfile
import threading
import time
from pathlib import Path
from typing import Iterator

from showharness_drake.agent.backends.cluster_slots import ClusterSlots, cluster_slots

# Waiting for a slot polls (flock has no "any one of N" wait); a model call
# takes seconds, so these steps cost nothing next to it.
POLL_FIRST_S = 0.005
POLL_MAX_S = 0.05
# A cluster's waiters poll its one ledger actor: more slowly, so that many
# waiting workers do not keep it busy.
CLUSTER_POLL_MAX_S = 0.5
SLOT_DIR_ENV = "SHOWHARNESS_ENDPOINT_SLOTS"


def split_base_urls(text: str) -> list[str]:
    """The URLs of a base_url field: one, or several separated by commas."""
    return [u.strip().rstrip("/") for u in text.split(",") if u.strip()]


def slot_root() -> Path:
    """Where the slot files live: $SHOWHARNESS_ENDPOINT_SLOTS, else the temp dir."""
    return Path(os.environ.get(SLOT_DIR_ENV) or Path(tempfile.gettempdir()) / "showharness-endpoints")


class _Endpoint:
    def __init__(self, url: str, cap: int | None, root: Path, cluster: ClusterSlots | None):
        self.url = url
        self.cap = cap
        self.cluster = cluster
        self.in_flight = 0              # calls from this process, for least-busy
        self.calls = 0                  # calls from this process, ever
        if cap is not None and cluster is None:
            self.folder = root / hashlib.sha256(url.encode()).hexdigest()[:20]
            self.folder.mkdir(parents=True, exist_ok=True)

    def try_slot(self):
        """A context holding one of the endpoint's slots (an open locked file,
        or a lease from the cluster's ledger), or None when all are taken."""
        if self.cap is None:
            return contextlib.nullcontext()
        if self.cluster is not None:
            return self.cluster.try_slot(self.url, self.cap)
        for index in range(self.cap):
            f = open(self.folder / f"slot-{index}.lock", "a")
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                f.close()
                continue
            return f                    # closing it releases the lock
        return None


class EndpointPool:
    """The endpoints of one backend; `with pool.endpoint() as base_url:` around one call."""

    def __init__(self, urls: list[str], max_concurrent: int | None = None, root: Path | None = None,
                 cluster: ClusterSlots | None = None):
        if not urls:
            raise ValueError("an endpoint pool needs at least one base URL")
        if max_concurrent is not None and max_concurrent < 1:
            raise ValueError(f"max_concurrent_calls {max_concurrent} must be >= 1")
        root = root or slot_root()
        self.endpoints = [_Endpoint(u, max_concurrent, root, cluster) for u in dict.fromkeys(urls)]
        self.max_concurrent = max_concurrent
        self._poll_max = CLUSTER_POLL_MAX_S if cluster is not None else POLL_MAX_S
        self._lock = threading.Lock()
        # Each process starts its tie-breaking at its own place, so that many
        # workers starting at once do not all choose the first URL.
        self._turn = random.Random(os.getpid()).randrange(len(self.endpoints))

    @property
    def urls(self) -> list[str]:
        return [e.url for e in self.endpoints]

    def _order(self) -> list[_Endpoint]:
        with self._lock:
            n = len(self.endpoints)
            rotated = [self.endpoints[(self._turn + i) % n] for i in range(n)]
            self._turn = (self._turn + 1) % n
            return sorted(rotated, key=lambda e: e.in_flight)   # stable: rotation breaks ties

    @contextlib.contextmanager
    def endpoint(self) -> Iterator[str]:
        """The base URL to call, held (a slot taken) until the block ends."""
        wait = POLL_FIRST_S
        while True:
            for e in self._order():
                slot = e.try_slot()
                if slot is not None:
                    break
            else:
                time.sleep(wait)
                wait = min(self._poll_max, wait * 2)
                continue
            break
        with self._lock:
            e.in_flight += 1
            e.calls += 1
        try:
            with slot:
                yield e.url
        finally:
            with self._lock:
                e.in_flight -= 1


_POOLS: dict[tuple, EndpointPool] = {}
_POOLS_LOCK = threading.Lock()


def shared_pool(urls: list[str], max_concurrent: int | None) -> EndpointPool:
    """The process's one pool for these URLs and cap: a VLM policy makes a new
    backend each episode, and least-busy must see the calls of all of them."""
    root, cluster = slot_root(), cluster_slots() if max_concurrent is not None else None
    key = (tuple(urls), max_concurrent, str(root), cluster.name if cluster else None)
    with _POOLS_LOCK:
        if key not in _POOLS:
            _POOLS[key] = EndpointPool(urls, max_concurrent, root, cluster)
        return _POOLS[key]
