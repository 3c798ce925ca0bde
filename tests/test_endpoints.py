"""Several model endpoints for one backend, the per-endpoint cap, and the
response cache under concurrent writers: real loopback servers speaking the
OpenAI wire format, real threads and real processes."""

import json
import os
import subprocess
import sys
import threading
import time

import pytest

from fake_providers import FakeOpenAIServer
from showharness_drake.agent.backends import BackendProfile, ModelRequest, ResponseCache, make_backend
from showharness_drake.agent.backends.endpoints import SLOT_DIR_ENV
from showharness_drake.config_errors import ConfigError

ANSWER_S = 0.15          # how long each server takes over an answer


class Gauge:
    """Counts a server's answers in progress and the most there ever were at once."""

    def __init__(self):
        self.lock = threading.Lock()
        self.now = 0
        self.most = 0

    def __call__(self, request_json):
        with self.lock:
            self.now += 1
            self.most = max(self.most, self.now)
        time.sleep(ANSWER_S)
        with self.lock:
            self.now -= 1
        return "MV_UP"


@pytest.fixture
def two_servers(tmp_path, monkeypatch):
    monkeypatch.setenv(SLOT_DIR_ENV, str(tmp_path / "slots"))
    gauges = Gauge(), Gauge()
    servers = [FakeOpenAIServer(g) for g in gauges]
    yield servers, gauges
    for s in servers:
        s.close()


def _profile(servers, cap=None, **kw):
    return BackendProfile(provider="vllm", model="m", base_url=",".join(s.base_url for s in servers),
                          max_concurrent_calls=cap, effort=None, **kw)


def _calls(profile, threads, per_thread, tag=""):
    """`threads` threads, each with a backend of its own (as each episode has),
    making `per_thread` calls; the endpoints that answered."""
    answered, errors = [], []

    def work(index):
        try:
            with make_backend(profile) as backend:
                for k in range(per_thread):
                    r = backend.complete(ModelRequest(role="controller", prompt=f"{tag}{index}.{k}"))
                    answered.append(r.request_record["endpoint"])
        except Exception as e:      # surfaced below
            errors.append(e)

    pool = [threading.Thread(target=work, args=(i,)) for i in range(threads)]
    for t in pool:
        t.start()
    for t in pool:
        t.join()
    assert not errors, errors
    return answered


def test_calls_spread_over_the_endpoints_and_the_cap_holds_across_threads(two_servers):
    servers, gauges = two_servers
    answered = _calls(_profile(servers, cap=2), threads=8, per_thread=3)
    assert len(answered) == 24
    counts = [s.request_count for s in servers]
    assert sum(counts) == 24 and min(counts) >= 6, counts        # both take a fair share
    assert sorted(set(answered)) == sorted(s.base_url for s in servers)
    assert [g.most for g in gauges] == [2, 2]                    # reached, never passed


def test_without_a_cap_calls_still_spread(two_servers):
    servers, gauges = two_servers
    _calls(_profile(servers), threads=6, per_thread=2)
    assert min(s.request_count for s in servers) >= 4
    assert max(g.most for g in gauges) >= 2


CHILD = """
import sys, threading
from showharness_drake.agent.backends import BackendProfile, ModelRequest, make_backend
urls, cap, tag = sys.argv[1], int(sys.argv[2]), sys.argv[3]
profile = BackendProfile(provider="vllm", model="m", base_url=urls, max_concurrent_calls=cap,
                         effort=None)
def work(i):
    with make_backend(profile) as b:
        for k in range(3):
            b.complete(ModelRequest(role="controller", prompt=f"{tag}{i}.{k}"))
threads = [threading.Thread(target=work, args=(i,)) for i in range(3)]
[t.start() for t in threads]
[t.join() for t in threads]
"""


def test_the_cap_holds_across_processes(two_servers):
    servers, gauges = two_servers
    urls = ",".join(s.base_url for s in servers)
    procs = [subprocess.Popen([sys.executable, "-c", CHILD, urls, "1", f"p{n}-"], env=os.environ,
                              stderr=subprocess.PIPE, text=True) for n in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    assert sum(s.request_count for s in servers) == 18
    assert min(s.request_count for s in servers) >= 3
    assert [g.most for g in gauges] == [1, 1]    # six threads in two processes, one call each


def test_a_dead_endpoint_is_retried_on_the_other(two_servers):
    servers, gauges = two_servers
    dead = servers[0].base_url
    servers[0].close()
    profile = BackendProfile(provider="vllm", model="m", effort=None, max_retries=2,
                             base_url=f"{dead},{servers[1].base_url}")
    backend = make_backend(profile, sleep=lambda s: None)
    for k in range(4):
        r = backend.complete(ModelRequest(role="controller", prompt=f"q{k}"))
        assert r.text == "MV_UP" and r.request_record["endpoint"] == servers[1].base_url
    # The cache and the records name the pool by its first URL, whichever answered.
    assert r.request_record["base_url"] == dead


@pytest.mark.parametrize("field,value,message", [
    ("base_url", "http://a/v1, ftp://b/v1", "'ftp://b/v1' must start with http://"),
    ("base_url", " , ", "names no URL"),
    ("max_concurrent_calls", 0, "must be >= 1"),
])
def test_profile_fields_are_checked(field, value, message):
    profile = BackendProfile(provider="vllm", model="m", **{field: value})
    with pytest.raises(ConfigError, match=message) as info:
        profile.validate()
    assert f"backend.{field}" in str(info.value)


WRITER = """
import json, sys
from showharness_drake.agent.backends import ResponseCache
cache, name = ResponseCache(sys.argv[1]), sys.argv[2]
for round in range(40):
    for k in range(10):
        key = f"{k:064x}"          # the same ten keys in both processes
        cache.put(key, {"raw": {"writer": name, "round": round}, "text": name * 2000})
        entry = cache.get(key)     # whatever is there must be whole
        assert entry is not None and entry["raw"]["writer"] in ("a", "b"), entry
    cache.put(f"{name}{round:063x}", {"raw": {"writer": name}, "text": "own"})
print(cache.misses)
"""


def test_the_cache_written_by_two_processes_at_once_stays_readable(tmp_path):
    folder = tmp_path / "cache"
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, str(folder), name],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for name in ("a", "b")]
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        assert out.strip() == "0"              # no read ever met a half-written entry
    cache = ResponseCache(folder)
    assert len(cache) == 10 + 2 * 40
    for path in folder.glob("*.json"):
        entry = json.loads(path.read_text())
        assert entry["key"] == path.stem and cache.get(path.stem) is not None
    assert not list(folder.glob(".*.tmp"))       # no temporary file left behind


def test_the_cluster_ledger_leases_slots_and_takes_back_a_dead_holders():
    """The Ray engine's ledger (its actor runs this class): `cap` slots per
    endpoint, given back at the end of a call or one lease after its holder
    stopped renewing."""
    from showharness_drake.agent.backends.cluster_slots import SlotLedger
    now = [0.0]
    ledger = SlotLedger(clock=lambda: now[0])
    url = "http://a:8000/v1"
    assert [ledger.acquire(url, 2, h, 10.0) for h in ("n1:1", "n2:7", "n3:9")] == [0, 1, None]
    assert ledger.acquire("http://b:8000/v1", 2, "n3:9", 10.0) == 0      # each endpoint its own
    ledger.release(url, 1, "n3:9")                                       # not its slot: no effect
    assert ledger.in_use(url) == 2
    ledger.release(url, 1, "n2:7")
    assert ledger.acquire(url, 2, "n3:9", 10.0) == 1
    now[0] = 8.0
    assert ledger.renew(url, [0], "n1:1", 10.0) == []                    # n1 renews; n3 does not
    now[0] = 12.0                                                        # n3 died: its lease ran out
    assert ledger.in_use(url) == 1 and ledger.acquire(url, 2, "n4:2", 10.0) == 1
    assert ledger.renew(url, [1], "n3:9", 10.0) == [1]                   # too late: it is n4's
    assert ledger.acquire(url, 2, "n5:5", 10.0) is None
