"""Model backends: one protocol for the harness, one small class per wire format.

    from showharness_drake.agent.backends import (
        ModelRequest, load_profile, make_backend, complete_token)

    backend = make_backend(load_profile("vllm"))
    token, response = complete_token(
        backend, ModelRequest(role="controller", prompt=..., images=obs.images),
        alphabet=vocabulary())

See base.py for the request/response types and errors, profiles.py for the
YAML profiles (diagrams/backends/*.yaml), factory.py for the backend a
profile names, cache.py for record/replay.
"""

from showharness_drake.agent.backends.anthropic import AnthropicBackend
from showharness_drake.agent.backends.base import (
    EFFORTS,
    RESPONSE_KINDS,
    AuthenticationError,
    BackendError,
    BackendTimeoutError,
    BackendUnavailableError,
    BadRequestError,
    CacheMissError,
    MalformedAnswerError,
    MissingKeyError,
    ModelBackend,
    ModelRequest,
    ModelResponse,
    RateLimitError,
    ResponseTooLargeError,
    ServerError,
    StructuredDecodingRefusedError,
    Usage,
    complete_json,
    complete_text,
    complete_token,
    extract_json_object,
    parse_token,
)
from showharness_drake.agent.backends.cache import ResponseCache, request_hash
from showharness_drake.agent.backends.factory import make_backend
from showharness_drake.agent.backends.gemini import GeminiBackend
from showharness_drake.agent.backends.http_backend import HTTPBackend
from showharness_drake.agent.backends.server_replies import parse_retry_after
from showharness_drake.agent.backends.images import EncodedImage, encode_image
from showharness_drake.agent.backends.openai_compat import (
    OPENAI_COMPATIBLE_PROVIDERS,
    OpenAICompatibleBackend,
)
from showharness_drake.agent.backends.profiles import (
    DEFAULT_BASE_URLS,
    PROVIDERS,
    BackendProfile,
    available_profiles,
    load_profile,
)
from showharness_drake.agent.backends.usage import UsageMeter, cost_usd

__all__ = [
    "AnthropicBackend", "AuthenticationError", "BackendError", "BackendProfile",
    "BackendTimeoutError", "BackendUnavailableError", "BadRequestError", "CacheMissError",
    "DEFAULT_BASE_URLS", "EFFORTS", "EncodedImage", "GeminiBackend", "HTTPBackend",
    "MalformedAnswerError", "MissingKeyError", "ModelBackend", "ModelRequest", "ModelResponse",
    "OPENAI_COMPATIBLE_PROVIDERS", "OpenAICompatibleBackend", "PROVIDERS", "RESPONSE_KINDS",
    "RateLimitError", "ResponseCache", "ResponseTooLargeError", "ServerError", "StructuredDecodingRefusedError", "Usage",
    "UsageMeter",
    "available_profiles", "complete_json", "complete_text", "complete_token", "cost_usd",
    "encode_image", "extract_json_object", "load_profile", "make_backend", "parse_retry_after",
    "parse_token", "request_hash",
]
