"""showharness-drake: Show-Harness as a Drake systems diagram.

    from showharness_drake import get_task, load_scenario, make_policy, prepare_trial, run_episode

    scenario = load_scenario("franka_sim")      # a packaged scenario, or a YAML path
    trial = prepare_trial(scenario, get_task("block_to_plate"), seed=0)   # condition= too
    policy = make_policy("oracle", trial)
    result = run_episode(trial, policy, out_dir="runs/api_demo")

The names below are imported on first use, so `import showharness_drake`
stays cheap (Drake loads with the first of them).
"""

import importlib

__version__ = "0.1.0"

_API = {
    "load_scenario": "showharness_drake.scenario",
    "get_task": "showharness_drake.tasks.registry",
    "prepare_trial": "showharness_drake.tasks.trial",
    "make_policy": "showharness_drake.policy_registry",
    "VlmSettings": "showharness_drake.agent.vlm_settings",
    "run_episode": "showharness_drake.episode",
    "EpisodeSession": "showharness_drake.episode",
    "read_episode": "showharness_drake.data.episodes",
}
__all__ = list(_API)


def __getattr__(name):
    if name not in _API:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_API[name]), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_API))
