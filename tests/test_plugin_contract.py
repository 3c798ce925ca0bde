"""The plugin contract of docs/architecture.md: the worked example there (a
module and a text file plus one registry entry) plugs into the VLM policy
with no other change, its hooks shape the decision, and off it leaves the
prompt byte-identical; and the Policy base class's defaults."""

import dataclasses
import re
import shutil
import types
from pathlib import Path

import pytest
from pydrake.math import RigidTransform

from fake_providers import FakeOpenAIServer
from showharness_drake.agent import plugins as registry
from showharness_drake.agent import prompting
from showharness_drake.agent.backends.factory import make_backend
from showharness_drake.agent.backends.profiles import BackendProfile
from showharness_drake.agent.plugins import DEFAULT_ENABLED
from showharness_drake.agent.policies.independent import IndependentArms
from showharness_drake.agent.policy import JointPolicy, Policy
from showharness_drake.agent.vlm_policy import VlmOptions, VlmPolicy
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.gumi.takeover import TakeoverPolicy
from test_plugins import observation

DOC = Path(__file__).resolve().parent.parent / "docs" / "architecture.md"
CHUNK = '{"decision":"MV_LEFT","reasoning":"WRIST: NO. PLAN: MV_LEFT, MV_DOWN, MV_LEFT"}'


def example_files() -> tuple[str, str]:
    """The worked example's module and text file, as the page shows them."""
    text = DOC.read_text()
    module = re.search(r"`agent/plugins/table_guard\.py`.*?```python\n(.*?)```", text, re.S)
    prompt = re.search(r"`agent/plugins/table_guard\.txt`.*?```\n(.*?)```", text, re.S)
    assert module and prompt, "the worked example is missing from docs/architecture.md"
    return module.group(1), prompt.group(1)


@pytest.fixture
def table_guard(tmp_path, monkeypatch):
    """The example's two files in a plugin folder and its class in the
    registry, after Action Chunking as the page says."""
    source, prompt = example_files()
    for path in prompting.PLUGINS_DIR.glob("*.txt"):
        shutil.copy(path, tmp_path / path.name)
    (tmp_path / "table_guard.txt").write_text(prompt)
    monkeypatch.setattr(prompting, "PLUGINS_DIR", tmp_path)
    module = types.ModuleType("table_guard")
    exec(compile(source, "table_guard.py", "exec"), module.__dict__)
    classes = {}
    for name, cls in registry.PLUGIN_CLASSES.items():
        classes[name] = cls
        if name == "action_chunking":
            classes["table_guard"] = module.TableGuard
    monkeypatch.setattr(registry, "PLUGIN_CLASSES", classes)
    return module.TableGuard


def near_the_table(height: float):
    obs = observation()
    pose = RigidTransform(obs.proprio.ee_pose.rotation(), [0.5, 0.0, height])
    return dataclasses.replace(obs, proprio=dataclasses.replace(obs.proprio, ee_pose=pose))


def decide(obs, plugins):
    prompts = []

    def answer(request):
        text = FakeOpenAIServer.request_text(request)
        prompts.append(text)
        if "ROLE: SubgoalPlanner" in text:
            return '{"subgoals": [{"id": "g", "target": "red block", "affordance": "body", ' \
                   '"motion": "GRASP", "description": "reach it", "completion": "held"}]}'
        return CHUNK

    with FakeOpenAIServer(answer) as server:
        profile = BackendProfile(provider="openai", base_url=server.base_url, model="m",
                                 api_key_env=None, image_size=None, max_retries=0)
        policy = VlmPolicy(make_backend(profile), EmbodimentSpec(), VlmOptions(plugins=plugins))
        decision = policy.decide(obs)
    return [a.token for a in decision.actions], prompts[-1]


@pytest.mark.parametrize("height", [0.02, 0.3])
def test_the_worked_example_plugs_in_and_shapes_the_decision(table_guard, height):
    units, prompt = decide(near_the_table(height), DEFAULT_ENABLED | {"table_guard"})
    rule = "Within 3 cm of the table, a PLAN stops before its first MV_DOWN."
    assert rule in prompt
    # Near the table the chunk ends before its MV_DOWN; higher up it runs whole.
    assert units == (["MV_LEFT"] if height < 0.03 else ["MV_LEFT", "MV_DOWN", "MV_LEFT"])
    off_units, off_prompt = decide(near_the_table(height), DEFAULT_ENABLED)
    assert off_units == ["MV_LEFT", "MV_DOWN", "MV_LEFT"] and rule not in off_prompt
    # Off, the prompt is the one a registry without the plugin gives.
    assert prompt.replace("\n" + rule, "") == off_prompt


def test_the_worked_example_is_listed_and_toggled_by_name(table_guard):
    assert registry.parse_plugin_list("+table_guard") == DEFAULT_ENABLED | {"table_guard"}


class OnlyDecides(Policy):
    name = "only_decides"


def test_policy_defaults_do_nothing():
    policy = OnlyDecides()
    policy.reset("task", 0)
    policy.attach_logs(print, print)
    assert policy.stats() is None and policy.shortest_steps is None
    assert policy.infrastructure_failure is None and not policy.privileged
    with pytest.raises(NotImplementedError):
        policy.decide(observation())
    # Wrappers forward the members, with nothing inside them or around a
    # policy that has none of its own.
    assert TakeoverPolicy().stats() is None and TakeoverPolicy().shortest_steps is None
    arms = IndependentArms({"left": OnlyDecides(), "right": OnlyDecides()})
    assert isinstance(arms, JointPolicy)
    assert arms.stats() is None and arms.infrastructure_failure is None
    arms.attach_logs(print, print)


def test_the_pages_registry_line_is_the_registry_with_the_example_after_chunking():
    block = re.search(r"joins\s+`PLUGIN_CLASSES`.*?```\n(.*?)```", DOC.read_text(), re.S)
    assert block, "the worked example's registry line is missing from docs/architecture.md"
    real = [cls.__name__ for cls in registry.PLUGIN_CLASSES.values()]
    after = real.index("ActionChunking") + 1
    assert re.findall(r"\b[A-Z]\w+", block.group(1)) == real[:after] + ["TableGuard"] + real[after:]
