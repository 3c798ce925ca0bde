"""Structured decoding: a request's JSON schema in each provider's wire form.

A role that knows the shape of its answer (the controller's output contract,
agent/answer_schema.py) puts a JSON schema on its request; the backend sends
it where the provider decodes under one:

  OpenAI-compatible (openai, vllm, sglang, ollama, openrouter, gemini_openai)
      "response_format": {"type": "json_schema", "json_schema":
                          {"name": ..., "strict": true, "schema": ...}}
      (platform.openai.com/docs/guides/structured-outputs; vLLM and SGLang
      take the same field for their structured outputs, Ollama >= 0.5 too)
  Gemini generateContent
      generationConfig.responseMimeType "application/json" and
      responseSchema, the OpenAPI 3.0 subset (upper-case types, enum,
      nullable, propertyOrdering); a schema outside that subset goes as
      responseJsonSchema instead (ai.google.dev/gemini-api/docs/structured-output)
  Anthropic Messages
      one tool whose input_schema is the schema and tool_choice naming it;
      the answer is the tool_use block's input. With extended thinking the
      API refuses a forced tool ("Thinking may not be enabled when
      tool_choice forces tool use"), so tool_choice is "auto" then
      (docs.anthropic.com/en/docs/build-with-claude/extended-thinking).

A profile with `structured_output: false` sends none of these (some local
servers lack them); a server that refuses the schema is one clear error
(`refuses_schema`), never a silent retry without it.
"""

from __future__ import annotations

import re

# Words of a provider's 400 message that point at the schema fields.
_SCHEMA_WORDS = re.compile(
    r"response_format|json_schema|response_?schema|responseJsonSchema|tool_choice|"
    r"input_schema|structured", re.IGNORECASE)
# JSON schema keys responseSchema has a form for.
_OPENAPI_KEYS = {"type", "enum", "properties", "required", "items", "description",
                 "additionalProperties"}
ANSWER_TOOL_DESCRIPTION = "Give your answer in the fields of the output contract."


def schema_name(role: str) -> str:
    """A name the providers accept ([a-zA-Z0-9_-], at most 64 characters)."""
    return (re.sub(r"[^A-Za-z0-9_-]", "_", role or "") or "answer")[:64]


def openai_response_format(role: str, schema: dict) -> dict:
    return {"type": "json_schema",
            "json_schema": {"name": schema_name(role), "strict": True, "schema": schema}}


def gemini_schema_fields(schema: dict) -> dict:
    """The generationConfig fields for `schema` (besides responseMimeType)."""
    converted = openapi_schema(schema)
    if converted is None:
        return {"responseJsonSchema": schema}
    return {"responseSchema": converted}


def openapi_schema(schema: dict) -> dict | None:
    """`schema` as Gemini's OpenAPI subset, or None when it uses more than the subset has."""
    if not isinstance(schema, dict) or set(schema) - _OPENAPI_KEYS:
        return None
    kind = schema.get("type")
    nullable = False
    if isinstance(kind, list):
        others = [k for k in kind if k != "null"]
        if len(others) != 1:
            return None
        kind, nullable = others[0], "null" in kind
    if not isinstance(kind, str):
        return None
    out: dict = {"type": kind.upper()}
    if nullable:
        out["nullable"] = True
    for key in ("description", "enum", "required"):
        if key in schema:
            out[key] = schema[key]
    if "items" in schema:
        items = openapi_schema(schema["items"])
        if items is None:
            return None
        out["items"] = items
    if "properties" in schema:
        properties = {}
        for name, sub in schema["properties"].items():
            properties[name] = openapi_schema(sub)
            if properties[name] is None:
                return None
        if not properties:      # an OBJECT needs properties in this subset
            return None
        out["properties"] = properties
        out["propertyOrdering"] = list(properties)   # answer in the contract's order
    return out


def anthropic_tool_fields(role: str, schema: dict, thinking: bool) -> dict:
    name = schema_name(role)
    return {"tools": [{"name": name, "description": ANSWER_TOOL_DESCRIPTION,
                       "input_schema": schema}],
            "tool_choice": {"type": "auto"} if thinking else {"type": "tool", "name": name}}


def refuses_schema(status: int, message: str) -> bool:
    """Whether a 4xx to a request that carried a schema is about the schema."""
    return status == 400 and bool(_SCHEMA_WORDS.search(message or ""))
