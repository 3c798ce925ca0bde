"""Policy columns: `name[:ARG]` as the user wrote it, parsed against the policy
registry, checked once before a run (the entry's `check` hook) and turned
into one trial's policy with the run's VLM options."""

from __future__ import annotations

import dataclasses
import re
import zlib

from showharness_drake.agent.vlm_settings import VlmSettings
from showharness_drake.eval.errors import EvalError
from showharness_drake.policy_registry import (
    POLICIES, FtOptions, UnknownPolicyError, make_policy)


@dataclasses.dataclass(frozen=True)
class PolicySpec:
    """One policy column: `name[:ARG]` as the user wrote it (the name in rows
    and tables), the registry entry it names and its typed options."""

    text: str
    kind: str                       # the registry name: oracle, scripted, vlm, ...
    options: object = None

    @property
    def slug(self) -> str:
        """A folder name for the policy."""
        slug = re.sub(r"[^A-Za-z0-9_.@+=-]", "_", re.sub(r"[:,]", "-", self.text))
        if len(slug) > 80:
            slug = f"{slug[:70]}-{zlib.crc32(self.text.encode()):08x}"
        return slug


def policy_help() -> str:
    return ", ".join(f"{name}:ARG" if e.from_arg else name for name, e in POLICIES.items())


def parse_policy(text: str) -> PolicySpec:
    kind, colon, arg = text.partition(":")
    entry = POLICIES.get(kind)
    if entry is None or (colon and entry.from_arg is None):
        raise EvalError(f"unknown policy {text!r}; use {policy_help()} "
                        "(e.g. scripted:MV_UP,DONE, vlm:gemini)")
    try:
        options = entry.from_arg(arg) if entry.from_arg else None
    except UnknownPolicyError as e:
        raise EvalError(f"policy {text!r}: {e}") from None
    return PolicySpec(text, kind, options)


def check_policy(spec: PolicySpec, scenario, vlm_settings, rigs=()) -> None:
    """Fail now, with the policy named, rather than in every trial. `rigs`:
    the scenarios of several arms that cells name."""
    check = POLICIES[spec.kind].check
    if check is None:
        return
    try:
        check(column_options(spec, vlm_settings), scenario, tuple(rigs))
    except Exception as e:
        raise EvalError(f"policy {spec.text!r}: {e}") from None


def column_options(spec: PolicySpec, vlm_settings):
    """The column's options; a VLM column (vlm, vlm-independent, cap) takes the
    run's VLM options (plugins, effort, ...) with its own backend (and keeps
    what its settings add to VlmSettings: cap's perception and turns); so
    does an ft column's planner (`ft:RUN,planner=PROFILE`), as sim's does."""
    if isinstance(spec.options, FtOptions) and spec.options.planner is not None:
        return dataclasses.replace(spec.options,
                                   planner=_with_run_flags(spec.options.planner, vlm_settings))
    if not isinstance(spec.options, VlmSettings):
        return spec.options
    return _with_run_flags(spec.options, vlm_settings)


def _with_run_flags(settings: VlmSettings, vlm_settings) -> VlmSettings:
    run = vlm_settings or VlmSettings()
    return dataclasses.replace(settings, **{f.name: getattr(run, f.name)
                                            for f in dataclasses.fields(VlmSettings)
                                            if f.name != "backend"})


def make_column_policy(spec: PolicySpec, trial, vlm_settings):
    return make_policy(spec.kind, trial, column_options(spec, vlm_settings))
