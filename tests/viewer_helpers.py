"""Real episodes for the viewer's tests, and `showharness view` run as a real
process on 127.0.0.1, stopped with Ctrl-C as a person would."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

from fake_providers import FakeOpenAIServer
from serving import cli_server
from showharness_drake.agent.backends.factory import make_backend
from showharness_drake.agent.backends.profiles import BackendProfile
from showharness_drake.agent.policies import ScriptedPolicy
from showharness_drake.agent.policies.independent import IndependentArms
from showharness_drake.agent.vlm_policy import VlmOptions, VlmPolicy
from showharness_drake.episode import run_episode
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial

SCRIPT = ["MV_FWD", "MV_LEFT@coarse", "GRASP", "MV_UP"]
# What the scripted model answers, one decision each.
ANSWERS = [{"decision": "MV_FWD", "reasoning": "The block is ahead of the gripper."},
           {"decision": "MV_LEFT", "reasoning": "Now the block is to the left."},
           {"decision": "DONE", "reasoning": "Close enough to stop here."}]


class _Interrupting(ScriptedPolicy):
    """Ctrl-C while deciding the third unit."""

    def decide(self, observation):
        if observation.step == 2:
            raise KeyboardInterrupt
        return super().decide(observation)


def record_scripted(out: Path) -> Path:
    run_episode(prepare_trial(load_scenario("franka_sim"), get_task("block_to_plate")),
                ScriptedPolicy(SCRIPT), out)
    return out


def record_vlm(out: Path) -> Path:
    """A VLM episode whose model is a real HTTP server on 127.0.0.1 answering ANSWERS."""
    scenario = load_scenario("franka_sim")
    answers = iter(json.dumps(a) for a in ANSWERS)
    with FakeOpenAIServer(lambda request: next(answers)) as server:
        profile = BackendProfile(provider="openai", base_url=server.base_url, model="gpt-test",
                                 api_key_env=None, image_size=128, max_retries=0)
        vlm = VlmPolicy(make_backend(profile), scenario.embodiment,
                        VlmOptions(plugins=frozenset()))
        run_episode(prepare_trial(scenario, get_task("block_to_plate"), seed=1), vlm, out)
    return out


def record_interrupted(out: Path) -> Path:
    try:
        run_episode(prepare_trial(load_scenario("franka_sim"), get_task("block_to_plate")),
                    _Interrupting(["MV_UP"] * 5), out)
    except KeyboardInterrupt:
        return out
    raise AssertionError("the episode was not interrupted")


def record_two_arm(out: Path) -> Path:
    rig = load_scenario("agilex_dual_sim")
    policy = IndependentArms({"left": ScriptedPolicy(["MV_UP", "MV_FWD"]),
                              "right": ScriptedPolicy(["MV_DOWN", "GRASP"])})
    run_episode(prepare_trial(rig, get_task("tidy_the_table")), policy, out)
    return out


@contextlib.contextmanager
def running_view(path: Path, *args: str, env: dict | None = None, startup_timeout: float = 60.0):
    """Yields (url, lines) of `showharness view PATH --port 0 ARGS`; on leaving,
    Ctrl-C, and the process must exit 0."""
    with cli_server(["view", str(path), "--port", "0", *args], "view: open", env=env,
                    startup_timeout=startup_timeout, stop_timeout=30) as (url, lines, _):
        yield url, lines
    assert "view stopped" in "".join(lines)
