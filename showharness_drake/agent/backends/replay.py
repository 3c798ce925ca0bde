"""Which backend profile a replay rebuilds its requests with: the recorded one.

A replay answers only requests whose body matches a recorded one bit for bit,
and the body holds the profile's model, effort (where the provider takes it in
the body), token limits and image size. So `--replay DIR` takes the profile
that recorded into DIR (cache.py keeps it), whatever the default backend is
today; `--model` / `--effort` given with it pick among several recorded
profiles. A folder recorded before profiles were kept replays with the profile
the flags name, as before.
"""

from __future__ import annotations

import dataclasses

from showharness_drake.agent.backends.cache import ResponseCache
from showharness_drake.agent.backends.profiles import BackendProfile

# The overrides a replay may pick a recorded profile by (the others are transport).
_PICKED_BY = ("model", "effort")


def replay_profile(cache: ResponseCache, flagged: BackendProfile, picks: dict) -> BackendProfile:
    """The profile to replay `cache` with. `flagged`: the profile the flags
    name (used when the folder kept none); `picks`: the --model / --effort
    given. A ValueError when no recorded profile, or more than one, fits."""
    fields = {f.name for f in dataclasses.fields(BackendProfile)}
    recorded = [BackendProfile(**{k: v for k, v in p.items() if k in fields})
                for p in cache.recorded_profiles()]
    if not recorded:
        return flagged
    wanted = {k: v for k, v in picks.items() if k in _PICKED_BY and v is not None}
    fitting = [p for p in recorded if all(getattr(p, k) == v for k, v in wanted.items())]
    if len(fitting) > 1:    # the flagged provider breaks a tie
        fitting = [p for p in fitting if p.provider == flagged.provider] or fitting
    if len(fitting) == 1:
        return fitting[0]
    held = "; ".join(f"{p.provider} {p.model} effort {p.effort}" for p in recorded)
    asked = ", ".join(f"--{k} {v}" for k, v in wanted.items())
    if not fitting:
        raise ValueError(f"--replay {cache.directory}: nothing was recorded with {asked}; "
                         f"the folder holds: {held}")
    raise ValueError(f"--replay {cache.directory} holds recordings of several profiles ({held}): "
                     f"pick one with --model and --effort")
