"""The code-as-policy agent's options and factory (the registry's `cap` entry).

`cap` takes the VLM agent's settings (the backend profile and its
command-line overrides: --backend, --model, --base-url, --effort, --cache)
plus its own two, given in eval's column form
`cap:PROFILE[,perception=privileged|visual][,turns=N]`."""

from __future__ import annotations

import dataclasses

from showharness_drake.agent.cap.policy import CapError, CapOptions
from showharness_drake.agent.vlm_settings import VlmSettings

MIN_PROGRAM_TOKENS = 2048     # a program is longer than one unit's answer


@dataclasses.dataclass
class CapSettings(VlmSettings):
    perception: str = "privileged"
    turns: int = CapOptions.max_turns


def cap_options(settings: VlmSettings) -> CapOptions:
    """The agent's options from its settings, checked (no backend, no key)."""
    options = CapOptions(perception=getattr(settings, "perception", "privileged"),
                         max_turns=getattr(settings, "turns", CapOptions.max_turns))
    options.check()
    return options


def cap_arg(text: str) -> CapSettings:
    """eval's `cap:PROFILE,perception=...,turns=N` (every part optional)."""
    words = [w.strip() for w in text.split(",")]
    profile, values = words[0] or VlmSettings.backend, {}
    for word in filter(None, words[1:]):
        name, eq, value = word.partition("=")
        if name == "perception" and eq:
            values["perception"] = value
        elif name == "turns" and eq and value.isdigit():
            values["turns"] = int(value)
        else:
            raise CapError(f"cap:{text}: after the profile come perception=privileged|visual "
                           f"and turns=N, e.g. cap:vllm,turns=3; got {word!r}")
    settings = CapSettings(backend=profile, **values)
    cap_options(settings)
    return settings


def camera_model(options: CapOptions, scenario):
    """The reference camera's model where the perception is visual (None otherwise)."""
    if options.perception != "visual":
        return None
    from showharness_drake.agent.cap.visual import CameraModel, CameraModelError
    try:
        return CameraModel.of(scenario.camera(scenario.reference_view))
    except CameraModelError as e:
        raise CapError(f"perception=visual: {e}") from None


def make_cap_policy(settings: VlmSettings, embodiment, scenario, objects=None):
    from showharness_drake.agent.cap.policy import CapPolicy
    from showharness_drake.agent.vlm_settings import _backend

    options = cap_options(settings)
    camera = camera_model(options, scenario)
    backend, profile = _backend(settings)
    options = dataclasses.replace(options, reference_view=scenario.reference_view,
                                  effort=profile.effort,
                                  max_tokens=max(profile.max_tokens, MIN_PROGRAM_TOKENS))
    return CapPolicy(backend, embodiment, options, objects, camera=camera)
