"""OpenAI Chat Completions, and every server that speaks it.

POST {base_url}/chat/completions for the providers "openai", "vllm",
"sglang", "ollama" (its /v1 endpoint), "openrouter" and "gemini_openai"
(Gemini's OpenAI-compatible endpoint). Images go as data URLs in image_url
content parts, each after a short text label naming its view, then the prompt.

Thinking effort, per provider (sources in the comments where it is set):
  openai, gemini_openai, ollama -> "reasoning_effort": effort
  openrouter                    -> "reasoning": {"effort": effort}
  vllm, sglang                  -> "chat_template_kwargs": {"enable_thinking": effort != "none"}
  effort None                   -> nothing is sent (the server's default).

Guided decoding (constrained answers):
  vllm,  response "token"  -> "structured_outputs": {"choice": [...alphabet]}
  sglang, response "token" -> "regex": "(A|B|...)"
  response "json" with a json_schema -> "response_format": {"type": "json_schema", ...,
                                        "strict": true} (structured.py)
  response "json" without one -> "response_format": {"type": "json_object"}
  (not for sglang, whose JSON constraint wants a schema).
"""

from __future__ import annotations

import re

from showharness_drake.agent.backends.base import BackendError, ModelRequest, Usage
from showharness_drake.agent.backends.http_backend import HTTPBackend, Settings
from showharness_drake.agent.backends.images import EncodedImage
from showharness_drake.agent.backends.structured import openai_response_format

OPENAI_COMPATIBLE_PROVIDERS = ("openai", "vllm", "sglang", "ollama", "openrouter",
                               "gemini_openai")

# reasoning_effort: OpenAI Chat Completions (reasoning models); Gemini's OpenAI
# compatibility maps low/medium/high to 1K/8K/24K thinking-token budgets and
# "none" to no thinking (ai.google.dev/gemini-api/docs/openai); Ollama lists
# reasoning_effort among the supported /v1/chat/completions fields
# (docs.ollama.com/api/openai-compatibility).
_REASONING_EFFORT = ("openai", "gemini_openai", "ollama")
# OpenRouter normalises reasoning across vendors under "reasoning":
# {"effort": "high" | "medium" | "low" | ...} (openrouter.ai/docs/use-cases/reasoning-tokens).
_REASONING_OBJECT = ("openrouter",)
# vLLM and SGLang have no effort scale for open models; hybrid thinking models
# (Qwen3 family and alike) switch thinking on/off through the chat template:
# chat_template_kwargs={"enable_thinking": False} (docs.vllm.ai features/
# reasoning_outputs; docs.sglang.io advanced_features/separate_reasoning).
# Templates without that variable ignore it, so sending it is harmless.
_CHAT_TEMPLATE_THINKING = ("vllm", "sglang")
# response_format {"type": "json_object"}: OpenAI JSON mode, and the servers
# that document it on their OpenAI-compatible endpoint.
_JSON_OBJECT_MODE = ("openai", "openrouter", "ollama", "gemini_openai", "vllm")
# OpenAI deprecated max_tokens in favour of max_completion_tokens (reasoning
# models reject max_tokens); the compatible servers all take max_tokens.
_MAX_COMPLETION_TOKENS = ("openai",)

_REGEX_SPECIAL = set(r".^$*+?{}[]\|()/")


def choice_regex(alphabet) -> str:
    """A regex matching exactly one member of `alphabet` (for SGLang's `regex`)."""
    def esc(s: str) -> str:
        return "".join("\\" + c if c in _REGEX_SPECIAL else c for c in s)
    return "(" + "|".join(esc(a) for a in alphabet) + ")"


_THINK_BLOCK = re.compile(r"^\s*<think>.*?</think>\s*", re.DOTALL)


def strip_thinking(text: str) -> str:
    """Drop a <think>...</think> preamble some open-model servers leave in the
    content (no reasoning parser configured)."""
    text = _THINK_BLOCK.sub("", text, count=1)
    stripped = text.lstrip()
    if stripped.startswith("<think>"):   # thinking never closed: cut off
        return ""
    if "</think>" in text and "<think>" not in text:  # template opened it for us
        return text.rsplit("</think>", 1)[1].lstrip()
    return text


class OpenAICompatibleBackend(HTTPBackend):
    """POST {base_url}/chat/completions, Authorization: Bearer <key> when a key is set."""

    def _path(self, request: ModelRequest) -> str:
        return "/chat/completions"

    def _auth_headers(self) -> dict[str, str]:
        headers = {}
        if self._api_key:
            headers["authorization"] = f"Bearer {self._api_key}"
        if self.provider == "openrouter":
            headers["x-title"] = "showharness-drake"   # optional app attribution
        return headers

    def _build_body(self, request: ModelRequest, s: Settings,
                    images: tuple[EncodedImage, ...], redact: bool) -> dict:
        messages: list[dict] = []
        if request.system:
            messages.append({"role": "system", "content": request.system})
        if images:
            content: list[dict] = []
            for img in images:
                content.append({"type": "text", "text": f"Image '{img.view}':"})
                content.append({"type": "image_url", "image_url": {
                    "url": img.redacted if redact else img.data_url}})
            content.append({"type": "text", "text": request.prompt})
            messages.append({"role": "user", "content": content})
        else:
            messages.append({"role": "user", "content": request.prompt})

        body: dict = {"model": self.model, "messages": messages}
        limit_key = "max_completion_tokens" if self.provider in _MAX_COMPLETION_TOKENS \
            else "max_tokens"
        body[limit_key] = s.wire_max_tokens()
        if s.temperature is not None:
            body["temperature"] = s.temperature

        if s.effort is not None:
            if self.provider in _REASONING_EFFORT:
                body["reasoning_effort"] = s.effort
            elif self.provider in _REASONING_OBJECT:
                body["reasoning"] = {"effort": s.effort}
            elif self.provider in _CHAT_TEMPLATE_THINKING:
                body["chat_template_kwargs"] = {"enable_thinking": s.effort != "none"}

        if request.response == "token" and request.alphabet:
            if self.provider == "vllm":
                # vLLM >= 0.12 removed guided_choice; the current form is
                # structured_outputs={"choice": [...]} (docs.vllm.ai/en/latest/
                # features/structured_outputs).
                body["structured_outputs"] = {"choice": list(request.alphabet)}
            elif self.provider == "sglang":
                # SGLang constrains with one of json_schema / regex / ebnf
                # (docs.sglang.io advanced_features/structured_outputs).
                body["regex"] = choice_regex(request.alphabet)
        elif request.response == "json":
            if s.json_schema is not None:
                body["response_format"] = openai_response_format(request.role, s.json_schema)
            elif self.provider in _JSON_OBJECT_MODE:
                body["response_format"] = {"type": "json_object"}
        return body

    def _parse(self, raw: dict) -> tuple[str, Usage, str | None]:
        choices = raw.get("choices")
        if not choices:
            err = raw.get("error")
            if err:
                msg = err.get("message") if isinstance(err, dict) else str(err)
                raise BackendError(
                    f"{self.provider} answered HTTP 200 with an error instead of a completion: "
                    f"{msg}. Retry later or use another model.", provider=self.provider)
            raise KeyError("choices")
        choice = choices[0]
        message = choice.get("message") or {}
        content = message.get("content")
        if isinstance(content, list):   # some servers return content parts
            content = "".join(p.get("text", "") for p in content
                              if isinstance(p, dict) and p.get("type", "text") == "text")
        text = strip_thinking(content or "")
        u = raw.get("usage") or {}
        prompt = int(u.get("prompt_tokens") or 0)
        completion = int(u.get("completion_tokens") or 0)
        total = int(u.get("total_tokens") or (prompt + completion))
        return text, Usage(prompt, completion, total), choice.get("finish_reason")
