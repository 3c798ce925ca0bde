"""`make_backend`: the ModelBackend for a provider profile.

It lives apart from profiles.py so that the profile type imports no backend
(the backends read a BackendProfile; a factory inside profiles.py made the
two import each other).

    backend = make_backend(load_profile("openai"), cache=ResponseCache("runs/cache"))
"""

import time

from showharness_drake.agent.backends.anthropic import AnthropicBackend
from showharness_drake.agent.backends.gemini import GeminiBackend
from showharness_drake.agent.backends.openai_compat import OpenAICompatibleBackend
from showharness_drake.agent.backends.profiles import BackendProfile


def make_backend(profile: BackendProfile, cache=None, sleep=time.sleep, client=None, **kwargs):
    """The ModelBackend for `profile`. The key is read now, from
    os.environ[profile.api_key_env] (MissingKeyError, naming the variable, when
    it is unset); extra kwargs (rng, seed, api_key) go to the backend class."""
    profile.validate()
    cls = {"gemini": GeminiBackend, "anthropic": AnthropicBackend}.get(
        profile.provider, OpenAICompatibleBackend)
    return cls(profile, cache=cache, sleep=sleep, client=client, **kwargs)
