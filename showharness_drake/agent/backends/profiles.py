"""Provider profiles: which API, which model, which key variable, which limits.

A profile is a small YAML file (diagrams/backends/<name>.yaml) loaded into
`BackendProfile` with the project's typed loader, so a broken field is named:
``backend.max_retries: invalid literal for int() ...``. `factory.make_backend`
turns a profile into a ModelBackend; callers override fields with dataclasses.replace:

    profile = dataclasses.replace(load_profile("openai"), model="gpt-5-mini")
    backend = make_backend(profile, cache=ResponseCache("runs/cache"))
"""

# No `from __future__ import annotations` here: pydrake's yaml_load_typed
# needs the real type objects of BackendProfile's fields.

import dataclasses
import math
import re
from pathlib import Path

from showharness_drake.agent.backends.base import EFFORTS
from showharness_drake.agent.backends.endpoints import split_base_urls
from showharness_drake.config_errors import ConfigError, load_typed
from showharness_drake.paths import BACKENDS_DIR

PROVIDERS = ("openai", "vllm", "sglang", "ollama", "openrouter", "gemini_openai",
             "gemini", "anthropic")

DEFAULT_BASE_URLS = {
    "openai": "https://api.openai.com/v1",
    "vllm": "http://127.0.0.1:8000/v1",
    "sglang": "http://127.0.0.1:30000/v1",
    "ollama": "http://127.0.0.1:11434/v1",
    "openrouter": "https://openrouter.ai/api/v1",
    "gemini_openai": "https://generativelanguage.googleapis.com/v1beta/openai",
    "gemini": "https://generativelanguage.googleapis.com/v1beta",
    "anthropic": "https://api.anthropic.com/v1",
}

_ENV_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_LOOKS_LIKE_A_KEY = re.compile(r"^(sk-|sk_|AIza|xai-|gsk_|hf_)")


@dataclasses.dataclass
class BackendProfile:
    provider: str = ""
    base_url: str = ""                 # empty: the provider's usual endpoint; several,
                                       # comma-separated: replicas of one server (endpoints.py)
    model: str = ""
    api_key_env: str | None = None     # the NAME of the variable holding the key
    image_size: int | None = 512       # longest side in pixels; None keeps the frames' size
    jpeg_quality: int = 90
    timeout_s: float = 120.0           # the most one attempt may take, connect to last byte
    max_retries: int = 4
    max_concurrent_calls: int | None = None   # per endpoint (machine; Ray: cluster); None: no cap
    max_wait_s: float = 60.0           # the longest wait between attempts (cuts Retry-After)
    max_response_bytes: int = 4_000_000   # a longer answer body fails the call
    effort: str | None = "medium"      # None | "none" | "low" | "medium" | "high"
    temperature: float | None = None
    max_tokens: int = 1024             # floor for a request's own answer budget
    structured_output: bool = True     # send a request's JSON schema (structured.py); off
                                       # for a server without structured decoding
    price_input_per_mtok: float | None = None    # USD per million prompt tokens
    price_output_per_mtok: float | None = None   # USD per million completion tokens

    def validate(self, root: str = "backend") -> None:
        if self.provider not in PROVIDERS:
            raise ConfigError(f"{root}.provider",
                              f"unknown provider {self.provider!r}; expected one of "
                              f"{', '.join(PROVIDERS)}")
        if not self.model.strip():
            raise ConfigError(f"{root}.model", "empty; name the model to call")
        if self.base_url and not split_base_urls(self.base_url):
            raise ConfigError(f"{root}.base_url", f"{self.base_url!r} names no URL")
        for url in split_base_urls(self.base_url):
            if not url.startswith(("http://", "https://")):
                raise ConfigError(f"{root}.base_url",
                                  f"{url!r} must start with http:// or https://")
        if self.max_concurrent_calls is not None and self.max_concurrent_calls < 1:
            raise ConfigError(f"{root}.max_concurrent_calls",
                              f"{self.max_concurrent_calls} must be >= 1 (or null: no cap)")
        if self.api_key_env is not None:
            if _LOOKS_LIKE_A_KEY.match(self.api_key_env) or not _ENV_NAME.match(self.api_key_env):
                # Never echo the value: it may be the secret itself.
                raise ConfigError(f"{root}.api_key_env",
                                  "must be the NAME of an environment variable (e.g. "
                                  "OPENAI_API_KEY), not the key itself; put the key in that "
                                  "variable")
        if self.effort is not None and self.effort not in EFFORTS:
            raise ConfigError(f"{root}.effort",
                              f"{self.effort!r} is not one of {', '.join(EFFORTS)} or null")
        if self.image_size is not None and self.image_size < 16:
            raise ConfigError(f"{root}.image_size", f"{self.image_size} is below 16 pixels")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"{root}.jpeg_quality", f"{self.jpeg_quality} is not in 1..100")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ConfigError(f"{root}.timeout_s", f"{self.timeout_s} must be a finite number > 0")
        if self.max_retries < 0:
            raise ConfigError(f"{root}.max_retries", f"{self.max_retries} must be >= 0")
        if not (math.isfinite(self.max_wait_s) and self.max_wait_s >= 0):
            raise ConfigError(f"{root}.max_wait_s",
                              f"{self.max_wait_s} must be a finite number >= 0")
        if self.max_response_bytes < 1024:
            raise ConfigError(f"{root}.max_response_bytes",
                              f"{self.max_response_bytes} is below 1024 bytes; a model answer "
                              f"with its JSON envelope needs more")
        if self.max_tokens < 1:
            raise ConfigError(f"{root}.max_tokens", f"{self.max_tokens} must be >= 1")
        for name in ("price_input_per_mtok", "price_output_per_mtok"):
            value = getattr(self, name)
            if value is not None and value < 0:
                raise ConfigError(f"{root}.{name}", f"{value} must be >= 0")

    def resolved_base_urls(self) -> list[str]:
        """Every endpoint, in the profile's order."""
        return split_base_urls(self.base_url) or [DEFAULT_BASE_URLS[self.provider].rstrip("/")]

    def resolved_base_url(self) -> str:
        """The first endpoint: the one that names the server in records and cache keys."""
        return self.resolved_base_urls()[0]


def available_profiles() -> list[str]:
    return sorted(p.stem for p in BACKENDS_DIR.glob("*.yaml"))


def load_profile(name_or_path) -> BackendProfile:
    """A bare name ("openai") is the packaged diagrams/backends/<name>.yaml; anything else is a path."""
    if isinstance(name_or_path, Path):
        path = name_or_path
    else:
        text = str(name_or_path)
        if "/" in text or "\\" in text or text.endswith((".yaml", ".yml")):
            path = Path(text)
        else:
            path = BACKENDS_DIR / f"{text}.yaml"
            if not path.is_file():
                raise ConfigError("backend", f"no profile named {text!r}; available: "
                                  f"{', '.join(available_profiles())} (or give a path to a "
                                  f"YAML file)")
    return load_typed(BackendProfile, Path(path), root="backend")

