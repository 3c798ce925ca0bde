"""The Python API: cheap to import, the README's example runs, and the docs'
VLM example script runs end to end against a loopback OpenAI-wire server."""

import json
import re
import runpy
import subprocess
import sys
from pathlib import Path

from fake_providers import FakeOpenAIServer

REPO = Path(__file__).resolve().parents[1]


def test_importing_the_package_loads_no_drake_until_a_name_is_used():
    code = ("import sys, showharness_drake as s; assert 'pydrake' not in sys.modules; "
            "assert callable(s.run_episode) and 'pydrake' in sys.modules; "
            "assert {'run_episode', 'load_scenario', 'make_policy'} <= set(dir(s))")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_the_readmes_python_example_runs(tmp_path, monkeypatch):
    readme = (REPO / "README.md").read_text()
    (code,) = [block for block in re.findall(r"```python\n(.*?)```", readme, re.S)
               if "from showharness_drake import" in block]
    monkeypatch.chdir(tmp_path)
    scope = {}
    exec(compile(code, "README.md", "exec"), scope)
    assert scope["result"].success
    assert (tmp_path / "runs" / "api_demo" / "video.mp4").is_file()


def test_the_docs_vlm_example_runs_against_a_loopback_server(tmp_path, monkeypatch, capsys):
    answers = iter(["MV_UP", "MV_UP", "DONE"])

    def model(request):
        if "ROLE: SubgoalPlanner" in FakeOpenAIServer.request_text(request):
            return json.dumps({"subgoals": [{"id": "lift", "target": "gripper", "affordance": "none",
                                             "motion": "LIFT", "description": "rise",
                                             "completion": "gripper high"}]})
        return json.dumps({"decision": next(answers), "reasoning": "scripted"})

    out = tmp_path / "episode"
    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    with FakeOpenAIServer(model) as server:
        monkeypatch.setattr(sys, "argv", ["vlm_episode.py", "--backend", "openai",
                                          "--base-url", server.base_url, "--model", "gpt-test",
                                          "--out", str(out)])
        runpy.run_path(str(REPO / "docs" / "examples" / "vlm_episode.py"), run_name="__main__")
    printed = capsys.readouterr().out
    assert "success=False steps=3 reason=done valid_answers=1.0" in printed
    assert f"video: {out / 'video.mp4'}" in printed and (out / "video.mp4").stat().st_size > 0
    from showharness_drake.data.episodes import read_episode
    steps = read_episode(out).steps
    assert [s["token"] for s in steps] == ["MV_UP", "MV_UP", "DONE"]
    assert all(r.path.endswith("/chat/completions") for r in server.requests)
