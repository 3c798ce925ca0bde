"""Gemini's native API: POST {base_url}/models/{model}:generateContent.

The key goes in the x-goog-api-key header. The user turn is one `contents`
entry whose parts are, per image, a text label and an inline_data part
(image/jpeg, base64), then the prompt text; the system prompt goes in
systemInstruction.

Thinking (generationConfig.thinkingConfig, ai.google.dev/gemini-api/docs/thinking):
  Gemini 3 and later take a thinkingLevel; low/medium/high are sent as is and
  "none" as "minimal" ("low" on Pro models, which cannot go lower).
  Gemini 2.5 takes a thinkingBudget in tokens; low/medium/high map to
  1024/8192/24576, the budgets Google's own OpenAI-compatible endpoint uses for
  reasoning_effort low/medium/high, and "none" to 0 (128, the floor, on 2.5 Pro,
  which cannot switch thinking off). Older models get no thinkingConfig.
  The two fields are mutually exclusive (the API answers 400 to both).
Thinking tokens come out of maxOutputTokens, so the limit sent is the answer's
budget plus the thinking budget (or THINKING_HEADROOM for levels).

Structured answers: response "json" sets responseMimeType application/json
(plus responseSchema when the request has a schema: structured.py); response "token"
sets responseMimeType text/x.enum with responseSchema {type: STRING, enum: [...]},
Gemini's constrained classification mode.

Usage: usageMetadata.promptTokenCount; completion = candidatesTokenCount +
thoughtsTokenCount (thinking is billed as output). The text is the candidate's
parts without those marked "thought": true.
"""

from __future__ import annotations

import httpx

import showharness_drake.agent.backends.call_errors as call_errors
from showharness_drake.agent.backends.base import (
    BackendError,
    MalformedAnswerError,
    ModelRequest,
    Usage,
)
from showharness_drake.agent.backends.http_backend import (
    THINKING_HEADROOM,
    HTTPBackend,
    Settings,
)
from showharness_drake.agent.backends.images import EncodedImage
from showharness_drake.agent.backends.structured import gemini_schema_fields

GEMINI_25_BUDGETS = {"none": 0, "low": 1024, "medium": 8192, "high": 24576}
GEMINI_25_PRO_MIN_BUDGET = 128


def _model_id(model: str) -> str:
    return model.split("/", 1)[1] if model.startswith("models/") else model


def thinking_config(model: str, effort: str | None) -> tuple[dict | None, int]:
    """(thinkingConfig or None, extra output tokens to allow for thinking)."""
    if effort is None:
        return None, 0
    m = _model_id(model).lower()
    if m.startswith(("gemini-1", "gemini-2.0", "gemini-pro", "gemini-ultra")):
        return None, 0                       # no thinking on these
    if m.startswith("gemini-2.5") or "-2.5-" in m:
        budget = GEMINI_25_BUDGETS[effort]
        if budget == 0 and "pro" in m:
            budget = GEMINI_25_PRO_MIN_BUDGET
        return {"thinkingBudget": budget}, budget
    level = effort
    if effort == "none":
        level = "low" if "pro" in m else "minimal"
    return {"thinkingLevel": level}, THINKING_HEADROOM.get(effort, 0)


class GeminiBackend(HTTPBackend):

    def _path(self, request: ModelRequest) -> str:
        return f"/models/{_model_id(self.model)}:generateContent"

    def _auth_headers(self) -> dict[str, str]:
        return {"x-goog-api-key": self._api_key} if self._api_key else {}

    def _build_body(self, request: ModelRequest, s: Settings,
                    images: tuple[EncodedImage, ...], redact: bool) -> dict:
        parts: list[dict] = []
        for img in images:
            parts.append({"text": f"Image '{img.view}':"})
            parts.append({"inline_data": {"mime_type": "image/jpeg",
                                          "data": img.redacted if redact else img.base64}})
        parts.append({"text": request.prompt})
        body: dict = {"contents": [{"role": "user", "parts": parts}]}
        if request.system:
            body["systemInstruction"] = {"parts": [{"text": request.system}]}

        thinking, headroom = thinking_config(self.model, s.effort)
        gc: dict = {"maxOutputTokens": s.max_tokens + headroom}
        if s.temperature is not None:
            gc["temperature"] = s.temperature
        if request.response == "json":
            gc["responseMimeType"] = "application/json"
            if s.json_schema is not None:
                gc.update(gemini_schema_fields(s.json_schema))
        elif request.response == "token" and request.alphabet:
            gc["responseMimeType"] = "text/x.enum"
            gc["responseSchema"] = {"type": "STRING", "enum": list(request.alphabet)}
        if thinking is not None:
            gc["thinkingConfig"] = thinking
        body["generationConfig"] = gc
        return body

    def _parse(self, raw: dict) -> tuple[str, Usage, str | None]:
        candidates = raw.get("candidates")
        if not candidates:
            if raw.get("error"):
                err = raw["error"]
                msg = err.get("message") if isinstance(err, dict) else str(err)
                raise BackendError(f"gemini answered HTTP 200 with an error: {msg}.",
                                   provider=self.provider)
            block = (raw.get("promptFeedback") or {}).get("blockReason")
            if block:
                raise MalformedAnswerError(
                    f"gemini blocked the prompt ({block}); rephrase the prompt or check the "
                    f"images.", raw_text="", provider=self.provider)
            raise KeyError("candidates")
        cand = candidates[0]
        parts = (cand.get("content") or {}).get("parts") or []
        text = "".join(p.get("text", "") for p in parts
                       if isinstance(p, dict) and not p.get("thought"))
        um = raw.get("usageMetadata") or {}
        prompt = int(um.get("promptTokenCount") or 0)
        completion = int(um.get("candidatesTokenCount") or 0) + int(um.get("thoughtsTokenCount") or 0)
        total = int(um.get("totalTokenCount") or (prompt + completion))
        return text, Usage(prompt, completion, total), cand.get("finishReason")

    def _classify_client_error(self, response: httpx.Response, message: str):
        # A bad key is HTTP 400 INVALID_ARGUMENT with reason API_KEY_INVALID.
        if response.status_code == 400 and ("API_KEY_INVALID" in response.text
                                            or "API key not valid" in message):
            return call_errors.auth_error(self, 400, message)
        return None

