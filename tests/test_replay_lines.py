"""The documented record line, then the documented replay lines, as written
(README.md and docs/usage.md): the replay needs no network, no key and none
of the recording's flags, and plays the same episode."""

import json
import re
import shlex
from pathlib import Path

import pytest

from fake_providers import FakeOpenAIServer
from showharness_drake.cli import main

ROOT = Path(__file__).resolve().parents[1]
KEY = "sk-test-replay-key-0123456789"
PLAN = {"subgoals": [{"id": "grasp_block", "target": "red block", "affordance": "block body",
                      "motion": "GRASP", "description": "close on the block",
                      "completion": "block between the fingers"}]}


def documented(path: str, flag: str) -> list[str]:
    """The `showharness sim --policy vlm ...` lines of `path`'s code blocks using `flag`."""
    blocks = re.findall(r"```bash\n(.*?)```", (ROOT / path).read_text(), re.DOTALL)
    lines = [line.split("#", 1)[0].strip() for block in blocks for line in block.splitlines()]
    found = [line for line in lines if line.startswith("showharness sim --policy vlm")
             and f"{flag} runs/cache" in line]
    assert found, f"{path} has no `showharness sim --policy vlm ... {flag} runs/cache` line"
    return found


def run(line: str, cache: Path, out: Path, *extra: str) -> int:
    argv = [cache.as_posix() if a == "runs/cache" else a for a in shlex.split(line)[1:]]
    return main([*argv, *extra, "--out", str(out)])


def rows(folder: Path, name: str) -> list[dict]:
    return [json.loads(line) for line in (folder / name).read_text().splitlines()]


def answer(request):
    text = FakeOpenAIServer.request_text(request)
    if "ROLE: SubgoalPlanner" in text:
        return json.dumps(PLAN)
    return json.dumps({"decision": "DONE", "reasoning": "WRIST: YES. the block is held"})


@pytest.mark.slow
def test_the_documented_replay_lines_replay_the_documented_recording(tmp_path, monkeypatch):
    [record] = documented("README.md", "--cache")
    replays = documented("README.md", "--replay") + documented("docs/usage.md", "--replay")
    cache = tmp_path / "cache"
    monkeypatch.setenv("OPENAI_API_KEY", KEY)
    with FakeOpenAIServer(answer, api_key=KEY) as server:
        # The README's line goes to api.openai.com; only the endpoint differs here.
        run(record, cache, tmp_path / "recorded", "--base-url", server.base_url)
        sent = server.request_count
    assert sent >= 2 and len(list(cache.glob("*.json"))) == sent
    recorded = rows(tmp_path / "recorded", "calls.jsonl")
    assert recorded[-1]["request"]["body"]["reasoning_effort"] == "medium"
    monkeypatch.delenv("OPENAI_API_KEY")
    monkeypatch.delenv("GEMINI_API_KEY", raising=False)
    for i, line in enumerate(replays):
        out = tmp_path / f"replayed{i}"
        run(line, cache, out)           # the server is gone: every answer from the cache
        calls = rows(out, "calls.jsonl")
        assert [c["cached"] for c in calls] == [True] * len(recorded), line
        assert [c["answer"] for c in calls] == [c["answer"] for c in recorded]
        assert [r["token"] for r in rows(out, "steps.jsonl")] == \
            [r["token"] for r in rows(tmp_path / "recorded", "steps.jsonl")]


def test_a_replay_of_a_folder_that_recorded_something_else_says_what_it_holds(tmp_path, capsys,
                                                                              monkeypatch):
    from showharness_drake.agent.backends import ResponseCache
    cache = ResponseCache(tmp_path / "cache")
    cache.note_profile({"provider": "openai", "model": "gpt-5.1", "effort": "medium"})
    monkeypatch.delenv("GEMINI_API_KEY", raising=False)
    assert main(["sim", "--policy", "vlm", "--replay", str(tmp_path / "cache"), "--model", "other",
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--model other" in err and "openai gpt-5.1 effort medium" in err
