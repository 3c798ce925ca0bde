"""The VLM agent's flags, made from VlmSettings' fields (their help and
choices live in the field metadata), and the settings read back from the
parsed arguments: one definition for sim, run, gumi, eval and dataset."""

from __future__ import annotations

import dataclasses
import typing

from showharness_drake.agent.vlm_settings import VlmSettings

# One `--policy vlm` names its profile with these; eval and dataset collect name
# it per column (vlm:<profile>), where one override would silently apply to all.
PROFILE_FIELDS = ("backend", "model", "base_url")
# A replay answers only requests recorded bit for bit: sim's seeded episode.
REPLAY_FIELD = "replay"


def _flag_fields(profile: bool, replay: bool) -> list[dataclasses.Field]:
    left_out = (() if profile else PROFILE_FIELDS) + (() if replay else (REPLAY_FIELD,))
    return [f for f in dataclasses.fields(VlmSettings)
            if "help" in f.metadata and f.name not in left_out]


def add_vlm_flags(group, *, profile: bool, replay: bool = False) -> None:
    """Add the VLM flags to `group`: every one, less the profile's
    (--backend, --model, --base-url) unless `profile`, and --replay unless
    `replay`."""
    types = typing.get_type_hints(VlmSettings)
    for field in _flag_fields(profile, replay):
        options = dict(field.metadata)
        if types[field.name] is bool:
            options["action"] = "store_true"
        else:
            options["default"] = field.default
        group.add_argument(f"--{field.name.replace('_', '-')}", **options)


def vlm_flags_typed(args) -> list[str]:
    """The VLM flags given other than their defaults, for a resume command
    line (`--flag=value`: a value such as -action_chunking stays attached)."""
    flags = []
    for field in _flag_fields(True, True):
        value = getattr(args, field.name, field.default)
        if value != field.default:
            name = f"--{field.name.replace('_', '-')}"
            flags.append(name if value is True else f"{name}={value}")
    return flags


def vlm_settings_from_args(args) -> VlmSettings:
    """The settings of the VLM flags this command has (the others keep their
    defaults), with the engines' --max-concurrent-model-calls where it has them."""
    values = {f.name: getattr(args, f.name) for f in _flag_fields(True, True)
              if hasattr(args, f.name)}
    if getattr(args, "max_concurrent_model_calls", None) is not None:
        values["max_concurrent_calls"] = args.max_concurrent_model_calls
    return VlmSettings(**values)
