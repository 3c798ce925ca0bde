"""Hostile and failing model servers, and eval workers whose parent dies.

Every server here is a real HTTP server on 127.0.0.1 (tests/fake_providers.py)
speaking the OpenAI wire format; every loop is bounded. The model "answers"
are fixed texts: these tests check what the harness does with what comes
back, not any model's judgement.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from fake_providers import FakeOpenAIServer
from showharness_drake.agent.backends.base import (
    AuthenticationError, BackendTimeoutError, MalformedAnswerError, ModelRequest,
    ResponseTooLargeError, ServerError)
from showharness_drake.agent.backends.cache import ResponseCache
from showharness_drake.agent.backends.factory import make_backend
from showharness_drake.agent.backends.profiles import BackendProfile
from showharness_drake.agent.vlm_policy import VlmOptions, VlmPolicy
from showharness_drake.agent.vlm_settings import VlmSettings
from showharness_drake.data.episodes import read_metadata
from showharness_drake.episode import run_episode
from showharness_drake.eval import Cell, read_results, run_suite, write_report
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial

CELLS = [Cell("block_to_plate")]
DONE = json.dumps({"decision": "DONE", "reasoning": "The task looks finished."})
# A key as a provider would issue it, and the environment variable holding it.
KEY = "sk-live-echo-7d1f2a9c4b8e6d3f0a5c"
KEY_ENV = "SHOWHARNESS_TEST_ECHO_KEY"


def profile(base_url: str, **fields) -> BackendProfile:
    values = dict(provider="vllm", base_url=base_url, model="test-model", api_key_env=None,
                  image_size=64, effort=None, max_retries=0)
    values.update(fields)
    return BackendProfile(**values)


def request() -> ModelRequest:
    return ModelRequest(role="controller", prompt="Answer with one unit.")


def write_profile(path: Path, base_url: str, **fields) -> None:
    values = dict(provider="vllm", base_url=base_url, model="test-model", api_key_env=None,
                  effort=None, image_size=64, timeout_s=10, max_retries=1)
    values.update(fields)
    path.write_text("".join(f"{k}: {'null' if v is None else v}\n" for k, v in values.items()))


def closed_port() -> int:
    """A loopback port nobody listens on (connections are refused)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# -- answer size ------------------------------------------------------------------------

@pytest.mark.parametrize("chunked", [False, True], ids=["content_length", "chunked"])
def test_a_50_mb_answer_is_cut_at_the_cap_never_retried_or_cached(tmp_path, chunked):
    with FakeOpenAIServer(lambda r: "MV_UP") as server:
        server.huge_next(50_000_000, chunked=chunked)
        cache = ResponseCache(tmp_path / "cache")
        backend = make_backend(profile(server.base_url, max_response_bytes=1_000_000,
                                       max_retries=2), cache=cache, sleep=lambda s: None)
        with pytest.raises(ResponseTooLargeError, match="max_response_bytes=1000000") as e:
            backend.complete(request())
        assert server.request_count == 1                        # not retried
        # The client hung up: the server got nowhere near its 50 MB.
        assert server.shaped_done.wait(10) and server.shaped_cut
        assert server.bytes_sent < 10_000_000
        assert len(cache) == 0 and len(str(e.value)) < 1000 and "xxxx" not in str(e.value)


def test_an_episode_against_a_50_mb_server_ends_as_an_outage_with_small_logs(scenario, tmp_path):
    with FakeOpenAIServer(lambda r: DONE) as server:
        for _ in range(3):                                      # every call, repairs included
            server.huge_next(50_000_000, chunked=True)
        backend = make_backend(profile(server.base_url), cache=ResponseCache(tmp_path / "cache"))
        policy = VlmPolicy(backend, scenario.embodiment, VlmOptions(plugins=frozenset()))
        out = tmp_path / "episode"
        result = run_episode(prepare_trial(scenario, get_task("block_to_plate")), policy, out)
    assert result.reason == "infrastructure_error" and not result.success
    assert "ResponseTooLargeError" in result.detail and "max_response_bytes" in result.detail
    logs = [p for p in out.iterdir() if p.suffix in (".json", ".jsonl")]
    assert sum(p.stat().st_size for p in logs) < 100_000
    assert len(ResponseCache(tmp_path / "cache")) == 0
    meta = read_metadata(out)
    assert meta["status"] == "finished" and meta["result"]["reason"] == "infrastructure_error"


# -- deadline -----------------------------------------------------------------------------

@pytest.mark.parametrize("headers_too", [False, True], ids=["body", "headers_and_body"])
def test_a_byte_dripping_server_is_cut_off_at_the_total_deadline(headers_too):
    # One byte every 20 ms never trips a per-read timeout; the whole answer
    # (~300 bytes) would take ~6 s, the attempt may take 1 s.
    with FakeOpenAIServer(lambda r: "MV_UP") as server:
        server.drip_next(0.02, headers_too=headers_too)
        backend = make_backend(profile(server.base_url, timeout_s=1.0))
        with pytest.raises(BackendTimeoutError, match=r"timeout_s=1 s, the limit of each attempt"):
            backend.complete(request())
        assert server.shaped_done.wait(15) and server.shaped_cut   # hung up mid-drip


# -- waits --------------------------------------------------------------------------------

def test_a_huge_retry_after_is_capped_and_the_wait_announced(capsys):
    with FakeOpenAIServer(lambda r: "MV_UP") as server:
        server.fail_next(429, headers={"Retry-After": "86400"})
        waits, said = [], []
        backend = make_backend(profile(server.base_url, max_retries=1, max_wait_s=3.0),
                               sleep=waits.append, announce=said.append)
        assert backend.complete(request()).text == "MV_UP"
        assert waits == [3.0] and len(said) == 1
        assert "HTTP 429" in said[0] and "86400 s" in said[0] and "max_wait_s=3 s" in said[0]
        assert "attempt 2 of 2" in said[0]
        # Without a listener of its own, the backend tells stderr.
        server.fail_next(503, headers={"Retry-After": "86400"})
        quiet = make_backend(profile(server.base_url, max_retries=1, max_wait_s=3.0),
                             sleep=waits.append)
        assert quiet.complete(request()).text == "MV_UP" and waits == [3.0, 3.0]
    err = capsys.readouterr().err
    assert err.startswith("waiting: vllm (test-model): HTTP 503") and "3 s before attempt 2" in err


# -- outages in an eval -----------------------------------------------------------------

@pytest.mark.parametrize("outage", ["http_503", "refused"])
def test_an_outage_in_eval_is_an_error_row_that_retry_errors_reruns(tmp_path, outage):
    profile_path = tmp_path / "local.yaml"
    policy = f"vlm:{profile_path}"
    out = tmp_path / "run"
    settings = VlmSettings(plugins="none")
    run = lambda **kw: run_suite(CELLS, [policy], trials=1, seed=0, workers=1, out=out,
                                 progress=False, vlm_settings=settings, **kw)
    with FakeOpenAIServer(lambda r: DONE) as server:
        if outage == "refused":
            write_profile(profile_path, f"http://127.0.0.1:{closed_port()}/v1")
        else:
            write_profile(profile_path, server.base_url)
            server.fail_next(503)
            server.fail_next(503)                               # both attempts
        [row] = run()
        assert row["reason"] == "error" and row["error_kind"] == "infrastructure"
        assert row["success"] is False and row["steps"] == 0
        error = "ServerError" if outage == "http_503" else "BackendUnavailableError"
        assert row["detail"].startswith(error)
        meta = read_metadata(out / row["episode"])
        assert meta["result"]["reason"] == "infrastructure_error"
        write_report([row], out)
        md = (out / "summary.md").read_text()
        assert "| block_to_plate | 0/0 (–) [1 error] |" in md
        assert "1 by the model server's failure (infrastructure)" in md
        assert "## Not scored" in md and f"| infrastructure | {error}" in md

        write_profile(profile_path, server.base_url)            # the server is back
        assert run().ran == 0                                   # resuming alone keeps the row
        retried = run(retry_errors=True)
        assert retried.ran == 1
        [row] = retried
        # Now the policy decided: DONE before the task held is its own failure.
        assert row["reason"] == "done" and "error_kind" not in row and row["decisions"] == 1
        write_report(retried, out)
        md = (out / "summary.md").read_text()
        assert "| block_to_plate | 0/1 (–) |" in md and "Not scored" not in md


# -- a server that echoes the key -------------------------------------------------------

@pytest.mark.parametrize("status, body, error", [
    (401, {"error": {"message": f"Incorrect API key provided: {KEY}"}}, AuthenticationError),
    # The echo hidden by a JSON escape (\u0073 is "s").
    (500, '{"error": {"message": "upstream rejected \\u0073' + KEY[1:] + '"}}', ServerError),
    (502, f"<html>bad gateway for {KEY}</html>", ServerError),
    (200, f"<html>proxy page for {KEY}</html>", MalformedAnswerError),
])
def test_an_echoed_key_is_redacted_from_errors(monkeypatch, status, body, error):
    monkeypatch.setenv(KEY_ENV, KEY)
    with FakeOpenAIServer(lambda r: "MV_UP") as server:
        server.fail_next(status, body=body)
        backend = make_backend(profile(server.base_url, api_key_env=KEY_ENV))
        with pytest.raises(error) as e:
            backend.complete(request())
        assert server.last_request.headers["authorization"] == f"Bearer {KEY}"
    text = str(e.value) + getattr(e.value, "raw_text", "")
    assert KEY not in text and KEY[1:] not in text and "[REDACTED]" in text


def test_an_echoed_key_is_redacted_from_everything_an_eval_records(tmp_path, monkeypatch):
    monkeypatch.setenv(KEY_ENV, KEY)
    holder = {"answers": 0}

    def echo(request_json):
        # The answer quotes the credential the request came with, in the plan
        # (events.jsonl) and in the reasoning (calls.jsonl, steps.jsonl, cache).
        server = holder["server"]
        said = server.last_request.headers["authorization"]
        holder["answers"] += 1
        if holder["answers"] == 2:      # planner, one controller answer, then an outage
            server.fail_next(500, body='{"error": {"message": "quota exceeded for \\u0073'
                                       + KEY[1:] + '"}}')
        return json.dumps({
            "subgoals": [{"id": "lift", "target": "red block", "affordance": "body",
                          "motion": "LIFT", "description": f"lift it ({said})",
                          "completion": "up"}],
            "decision": "MV_UP", "reasoning": f"WRIST: NO. Called with {said}."})

    profile_path = tmp_path / "openai_like.yaml"
    out, cache = tmp_path / "run", tmp_path / "cache"
    with FakeOpenAIServer(echo, api_key=KEY) as server:
        holder["server"] = server
        write_profile(profile_path, server.base_url, provider="openai", api_key_env=KEY_ENV,
                      max_retries=0)
        settings = VlmSettings(plugins="subtask_planning", cache=str(cache))
        [row] = run_suite(CELLS, [f"vlm:{profile_path}"], trials=1, seed=0, workers=1, out=out,
                          progress=False, vlm_settings=settings)
        assert server.request_count == 3
    assert row["reason"] == "error" and row["error_kind"] == "infrastructure"
    assert "[REDACTED]" in row["detail"] and row["steps"] == 1
    write_report([row], out)
    recorded = [p for folder in (out, cache) for p in folder.rglob("*") if p.is_file()]
    names = {p.name for p in recorded}
    assert {"calls.jsonl", "events.jsonl", "steps.jsonl", "metadata.json", "results.jsonl",
            "summary.md"} <= names and len(list(cache.glob("*.json"))) == 2
    for path in recorded:
        data = path.read_bytes()
        assert KEY.encode() not in data and KEY[1:].encode() not in data, path
    episode = out / row["episode"]
    for name in ("calls.jsonl", "events.jsonl", "steps.jsonl"):
        assert b"[REDACTED]" in (episode / name).read_bytes(), name


# -- eval workers whose parent dies -----------------------------------------------------

def _children(parent: int) -> list[int]:
    """The multiprocessing workers (spawn_main) whose parent is `parent`, from /proc."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == parent and b"spawn_main" in cmdline:
            found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for its new parent to reap it has exited)."""
    try:
        os.kill(pid, 0)
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (ProcessLookupError, FileNotFoundError):
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_eval_workers_exit_when_their_parent_is_killed(tmp_path, signum):
    release = threading.Event()

    def stalled(request_json):          # a model that thinks until the test ends
        release.wait(120)
        return DONE

    workers: list[int] = []
    parent = None
    with FakeOpenAIServer(stalled) as server:
        try:
            profile_path = tmp_path / "stalled.yaml"
            write_profile(profile_path, server.base_url, timeout_s=300)
            out, log = tmp_path / "run", tmp_path / "parent.log"
            with log.open("w") as err:    # the child keeps its own copy
                parent = subprocess.Popen(
                    [sys.executable, "-m", "showharness_drake.cli", "eval", "--suite", "smoke",
                     "--policy", f"vlm:{profile_path}", "--plugins", "none", "--trials", "2",
                     "--workers", "2", "--out", str(out)],
                    stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
            deadline = time.monotonic() + 180
            while time.monotonic() < deadline and parent.poll() is None:
                workers = _children(parent.pid)
                if len(workers) == 2 and server.request_count >= 1:
                    break                   # both started, a trial waits on the model
                time.sleep(0.2)
            assert len(workers) == 2 and server.request_count >= 1, log.read_text()
            os.kill(parent.pid, signum)
            parent.wait(timeout=60)
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and any(_alive(pid) for pid in workers):
                time.sleep(0.2)
            assert not [pid for pid in workers if _alive(pid)]
            # The trial in progress closed its episode as interrupted: a resume reruns it.
            states = [read_metadata(p.parent)["status"] for p in out.rglob("metadata.json")]
            assert "interrupted" in states and "running" not in states
            assert read_results(out / "results.jsonl") == []
        finally:
            release.set()
            for pid in workers:             # today's main leaves them behind
                if _alive(pid):
                    os.kill(pid, signal.SIGKILL)
            if parent is not None and parent.poll() is None:
                parent.kill()
                parent.wait()


WATCHED_CHILD = """
import sys, time
from showharness_drake.eval import lifeline
lifeline._set_parent_death_signal = lambda signum: None    # as where there is no prctl
lifeline.exit_with_parent(int(sys.argv[1]), grace_s=2.0)
print("ready", flush=True)
time.sleep(120)
"""
PARENT_OF_ONE = """
import os, subprocess, sys
child = subprocess.Popen([sys.executable, "-c", sys.argv[1], str(os.getpid())])
print(child.pid, flush=True)
child.wait(120)     # lives as long as its child (or until killed)
"""


def test_without_a_parent_death_signal_the_watchdog_ends_the_worker():
    parent = subprocess.Popen([sys.executable, "-c", PARENT_OF_ONE, WATCHED_CHILD],
                              stdout=subprocess.PIPE, text=True, start_new_session=True)
    child = None
    try:
        child = int(parent.stdout.readline())
        assert parent.stdout.readline().strip() == "ready"     # the child's own line
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=30)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and _alive(child):
            time.sleep(0.1)
        assert not _alive(child)
    finally:
        if child is not None and _alive(child):
            os.kill(child, signal.SIGKILL)
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        parent.stdout.close()
