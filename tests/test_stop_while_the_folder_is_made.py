"""A stop signal that lands while an episode's folder is being made (the
recorder's first lines: the claim on steps.jsonl, the frame folders, the
first metadata.json) is raised once the recorder exists, which closes the
folder as `interrupted`: no folder is left `running` or without its
metadata. A real SIGINT, raised by a line tracer at each line."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from showharness_drake.data.episodes import read_metadata

_STOP_AT_EVERY_LINE = """
import inspect, json, signal, sys
from showharness_drake import interrupts
from showharness_drake.agent.policies import ScriptedPolicy
from showharness_drake.data.recorder import EpisodeRecorder
from showharness_drake.episode import EpisodeSession
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial

def tracer_for(filename, line):
    def local(frame, event, arg):
        if event == "line" and frame.f_lineno == line:
            sys.settrace(None)
            signal.raise_signal(signal.SIGINT)
        return local
    return lambda frame, event, arg: local if frame.f_code.co_filename == filename else None

trial = prepare_trial(load_scenario(DEFAULT_SCENARIO), get_task("block_to_plate"))
function = EpisodeRecorder.__init__
lines, start = inspect.getsourcelines(function)
for line in range(start + 1, start + len(lines)):
    out = f"{sys.argv[1]}/{line}"
    stopped = False
    with interrupts.stop_signals_interrupt():
        try:
            sys.settrace(tracer_for(function.__code__.co_filename, line))
            EpisodeSession(trial, ScriptedPolicy(["MV_UP"]), out).__exit__(None, None, None)
        except KeyboardInterrupt:
            stopped = True
        finally:
            sys.settrace(None)
    print(json.dumps([out, line, stopped]))
"""


@pytest.mark.slow
def test_a_stop_while_the_episode_folder_is_made_closes_it_interrupted(tmp_path):
    result = subprocess.run([sys.executable, "-c", _STOP_AT_EVERY_LINE, str(tmp_path)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr[-2000:]
    cases = [json.loads(line) for line in result.stdout.splitlines()]
    stopped = [(out, line) for out, line, was_stopped in cases if was_stopped]
    assert len(stopped) > 10
    for out, line in stopped:
        meta = read_metadata(out)
        assert meta["status"] == "interrupted" and meta["steps_recorded"] == 0, (line, meta)
        assert Path(out, "steps.jsonl").stat().st_size == 0, line
