"""The zero-shot VLM policy's typed options and its factories (the registry's
`vlm` entries): a backend profile with command-line overrides, the plugins,
the response cache, the action representation and a demonstration video; on
a two-arm rig, the joint form or one agent per arm (`arms`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from showharness_drake.agent.representation import MODES
from showharness_drake.embodiment import EmbodimentSpec

ARMS_FORMS = ("joint", "independent")
EFFORTS = ("low", "medium", "high")


def _flag(default, help: str, **argparse_options):
    """A field that is also a command-line flag of every VLM subcommand
    (commands/vlm_flags.py): its help text and argparse extras (choices)."""
    return dataclasses.field(default=default, metadata={"help": help, **argparse_options})


@dataclasses.dataclass
class VlmSettings:
    """Command-line choices for --policy vlm."""

    # The paper's default configuration (Sec. 4): Gemini-3.1 Pro, medium thinking effort.
    backend: str = _flag("gemini", "a packaged provider profile (diagrams/backends/: gemini, the "
                         "paper's default; openai, vllm, sglang, ollama, openrouter, "
                         "gemini_openai, anthropic) or a YAML path")
    model: str | None = _flag(None, "override the profile's model")
    base_url: str | None = _flag(None, "override the profile's base URL")
    # See agent.plugins.parse_plugin_list.
    plugins: str | None = _flag(None, "'default', 'all', 'none', a list, or edits like "
                                "-action_chunking,+visual_prompt (write --plugins=-name)")
    effort: str | None = _flag(None, "thinking effort", choices=EFFORTS)  # None: the profile's
    cache: str | None = _flag(None, "cache model responses in this directory")  # read-through
    replay: str | None = _flag(None, "replay an episode from this cache with no network calls, "
                               "with the backend profile that recorded it")
    representation: str = _flag("names_conventions", "how the action alphabet is shown",
                                choices=MODES)
    rotation: bool = _flag(False, "offer ROTATE_CW / ROTATE_CCW (tasks that need them always do)")
    demo_video: str | None = _flag(None, "a demonstration video the planner learns the procedure "
                                   "from")
    demo_frames: int = 8
    # On a rig of several arms: "joint", one model call naming a unit per arm
    # (agent/joint_vlm_policy.py), or "independent", one single-arm agent per arm.
    arms: str = _flag("joint", "two-arm rigs: one model call naming a unit per arm (joint, the "
                      "paper's), or one single-arm agent per arm (independent)", choices=ARMS_FORMS)
    # A cap on concurrent calls per endpoint (None: the profile's max_concurrent_calls);
    # the engines' --max-concurrent-model-calls, not a flag of its own.
    max_concurrent_calls: int | None = None


def _backend(settings: VlmSettings):
    """The backend of the settings' profile, its overrides applied, and the profile."""
    from showharness_drake.agent.backends.cache import ResponseCache
    from showharness_drake.agent.backends.factory import make_backend
    from showharness_drake.agent.backends.profiles import load_profile

    from showharness_drake.agent.backends.replay import replay_profile

    profile = load_profile(settings.backend)
    overrides = {k: v for k, v in (("model", settings.model), ("base_url", settings.base_url),
                                   ("effort", settings.effort),
                                   ("max_concurrent_calls", settings.max_concurrent_calls))
                 if v is not None}
    profile = dataclasses.replace(profile, **overrides)
    profile.validate()
    cache = None
    if settings.replay:
        cache = ResponseCache(settings.replay, mode="replay")
        # Replay what was recorded: the recording's profile rebuilds the same bodies.
        profile = replay_profile(cache, profile, overrides)
        profile.validate()
    elif settings.cache:
        cache = ResponseCache(settings.cache, mode="readwrite")
    return make_backend(profile, cache=cache), profile


def make_vlm_policy(settings: VlmSettings, embodiment: EmbodimentSpec,
                    reference_view: str = "agentview"):
    from showharness_drake.agent.plugins import parse_plugin_list
    from showharness_drake.agent.vlm_policy import VlmOptions, VlmPolicy

    plugins = parse_plugin_list(settings.plugins)  # a typo fails before any key is needed
    backend, profile = _backend(settings)
    demo = read_video_frames(settings.demo_video, settings.demo_frames) if settings.demo_video else ()
    options = VlmOptions(plugins=plugins, effort=profile.effort,
                         representation=settings.representation, rotation=settings.rotation,
                         max_tokens=profile.max_tokens, demo_frames=demo,
                         reference_view=reference_view)
    return VlmPolicy(backend, embodiment, options)


def joint_vlm_options(settings: VlmSettings, scenario):
    """The joint form's options for a two-arm scenario, checked (no key
    needed). Its plugins default to the per-arm state plugins it takes;
    --plugins edits apply to those."""
    from showharness_drake.agent.joint_vlm_policy import JOINT_PLUGINS, JointVlmPolicy
    from showharness_drake.agent.plugins import parse_plugin_list
    from showharness_drake.agent.vlm_policy import VlmOptions

    plugins = parse_plugin_list(settings.plugins, base=JOINT_PLUGINS)
    if settings.demo_video:
        raise ValueError("--demo-video feeds the single-arm planner; the joint form's per-arm "
                         "planners take no video: use --arms independent")
    options = VlmOptions(plugins=plugins, representation=settings.representation,
                         rotation=settings.rotation, reference_view=scenario.reference_view)
    JointVlmPolicy.check({a.name: a.embodiment for a in scenario.arms}, options)
    return options


def make_joint_vlm_policy(settings: VlmSettings, scenario):
    from showharness_drake.agent.joint_vlm_policy import JointVlmPolicy

    options = joint_vlm_options(settings, scenario)
    backend, profile = _backend(settings)
    options = dataclasses.replace(options, effort=profile.effort, max_tokens=profile.max_tokens)
    return JointVlmPolicy(backend, {a.name: a.embodiment for a in scenario.arms},
                          {a.name: list(a.views) for a in scenario.arms}, options)


def read_video_frames(path: str, count: int) -> tuple:
    """`count` frames sampled evenly, in order, as RGB arrays."""
    import cv2
    video = cv2.VideoCapture(str(path))
    try:
        total = int(video.get(cv2.CAP_PROP_FRAME_COUNT))
        if not video.isOpened() or total <= 0:
            raise ValueError(f"--demo-video: cannot read a video from {path}")
        frames = []
        for index in np.linspace(0, total - 1, min(count, total)).round().astype(int):
            video.set(cv2.CAP_PROP_POS_FRAMES, int(index))
            ok, frame = video.read()
            if not ok:
                raise ValueError(f"--demo-video: frame {index} of {path} cannot be decoded")
            frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
        return tuple(frames)
    finally:
        video.release()
