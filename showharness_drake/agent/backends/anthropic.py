"""Anthropic Messages API: POST {base_url}/messages.

Headers: x-api-key and anthropic-version: 2023-06-01. The user turn holds, per
image, a text label and an image block (source type base64, media_type
image/jpeg), then the prompt as a text block; the system prompt is the
top-level `system` field.

Thinking: effort low/medium/high -> thinking {"type": "enabled",
"budget_tokens": 1024 / 4096 / 16000} (1024 is the API's minimum). The budget
counts against max_tokens, which must exceed it, so max_tokens is sent as the
answer's budget plus the thinking budget. Thinking does not allow a modified
temperature, so temperature is left out while thinking is on. effort "none"
or None sends no thinking field (thinking is off by default).

The text is the concatenation of the `text` blocks (`thinking` and
`redacted_thinking` blocks are skipped), or with a JSON schema on the request
(sent as a tool, structured.py) the JSON of the tool_use block's input. Usage: usage.input_tokens (plus any
prompt-cache read/creation tokens), usage.output_tokens.
"""

from __future__ import annotations

import json

from showharness_drake.agent.backends.base import BackendError, ModelRequest, Usage
from showharness_drake.agent.backends.http_backend import HTTPBackend, Settings
from showharness_drake.agent.backends.images import EncodedImage
from showharness_drake.agent.backends.structured import anthropic_tool_fields

ANTHROPIC_VERSION = "2023-06-01"
THINKING_BUDGETS = {"low": 1024, "medium": 4096, "high": 16000}


class AnthropicBackend(HTTPBackend):

    def _path(self, request: ModelRequest) -> str:
        return "/messages"

    def _auth_headers(self) -> dict[str, str]:
        headers = {"anthropic-version": ANTHROPIC_VERSION}
        if self._api_key:
            headers["x-api-key"] = self._api_key
        return headers

    def _build_body(self, request: ModelRequest, s: Settings,
                    images: tuple[EncodedImage, ...], redact: bool) -> dict:
        content: list[dict] = []
        for img in images:
            content.append({"type": "text", "text": f"Image '{img.view}':"})
            content.append({"type": "image", "source": {
                "type": "base64", "media_type": "image/jpeg",
                "data": img.redacted if redact else img.base64}})
        content.append({"type": "text", "text": request.prompt})
        body: dict = {"model": self.model, "max_tokens": s.max_tokens,
                      "messages": [{"role": "user", "content": content}]}
        if request.system:
            body["system"] = request.system
        budget = THINKING_BUDGETS.get(s.effort) if s.effort else None
        if budget:
            body["thinking"] = {"type": "enabled", "budget_tokens": budget}
            body["max_tokens"] = s.max_tokens + budget
        elif s.temperature is not None:
            body["temperature"] = s.temperature
        if request.response == "json" and s.json_schema is not None:
            body.update(anthropic_tool_fields(request.role, s.json_schema, bool(budget)))
        return body

    def _parse(self, raw: dict) -> tuple[str, Usage, str | None]:
        if raw.get("type") == "error":
            err = raw.get("error") or {}
            raise BackendError(
                f"anthropic answered HTTP 200 with an error: {err.get('message', err)}.",
                provider=self.provider)
        blocks = raw["content"]
        tool = next((b for b in blocks if isinstance(b, dict) and b.get("type") == "tool_use"
                     and isinstance(b.get("input"), dict)), None)
        if tool is not None:   # the structured answer: the contract's fields as tool input
            text = json.dumps(tool["input"], ensure_ascii=False)
        else:
            text = "".join(b.get("text", "") for b in blocks
                           if isinstance(b, dict) and b.get("type") == "text")
        u = raw.get("usage") or {}
        prompt = (int(u.get("input_tokens") or 0) + int(u.get("cache_creation_input_tokens") or 0)
                  + int(u.get("cache_read_input_tokens") or 0))
        completion = int(u.get("output_tokens") or 0)
        return text, Usage(prompt, completion, prompt + completion), raw.get("stop_reason")
