"""Structured decoding as the fake provider servers see it (fake_providers.py).

Each format's `schema_problem(request, reject, require)` is what the real API
would answer HTTP 400 with, or None: a schema that breaks the provider's rules
(OpenAI strict mode: every object closed and every property required;
Gemini's responseSchema: upper-case OpenAPI types, no additionalProperties, an
OBJECT with properties; Anthropic: a forced tool while thinking is on), a
server that takes no schema at all (`reject`, like a local server without
structured outputs), or, for a test that needs every call structured, a
request without one (`require`). `anthropic_tool_use` shapes the reply as
Anthropic does when the request offers the answer tool: a tool_use block.
"""

from __future__ import annotations

import json
import re

_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_OPENAPI_TYPES = {"STRING", "NUMBER", "INTEGER", "BOOLEAN", "ARRAY", "OBJECT"}


def openai_schema(request: dict) -> dict | None:
    rf = request.get("response_format")
    return rf if isinstance(rf, dict) and rf.get("type") == "json_schema" else None


def gemini_schema(request: dict):
    gc = request.get("generationConfig") or {}
    return gc.get("responseSchema") if gc.get("responseMimeType") == "application/json" \
        else None


def anthropic_tool(request: dict) -> dict | None:
    tools = request.get("tools") or []
    return tools[0] if tools else None


def _strict_problem(schema: dict, where: str) -> str | None:
    if not isinstance(schema, dict):
        return f"{where}: a schema must be an object"
    if schema.get("type") == "object":
        props = schema.get("properties") or {}
        if schema.get("additionalProperties") is not False:
            return (f"Invalid schema for response_format: In context={where}, "
                    f"'additionalProperties' is required to be supplied and to be false.")
        if sorted(schema.get("required") or []) != sorted(props):
            return (f"Invalid schema for response_format: In context={where}, 'required' is "
                    f"required to be supplied and to be an array including every key in properties.")
        for name, sub in props.items():
            problem = _strict_problem(sub, f"{where}.{name}")
            if problem:
                return problem
    if "enum" in schema and not all(isinstance(v, str) for v in schema["enum"]):
        return f"Invalid schema for response_format: {where}: enum values must be strings here"
    return None


def openai_problem(request: dict, reject: bool, require: bool) -> str | None:
    rf = openai_schema(request)
    if rf is None:
        return "this server requires response_format json_schema" if require else None
    if reject:
        return "response_format.type 'json_schema' is not supported by this server"
    spec = rf.get("json_schema") or {}
    if not _NAME.match(str(spec.get("name", ""))):
        return "Invalid 'response_format.json_schema.name': must match ^[a-zA-Z0-9_-]{1,64}$"
    if spec.get("strict") is True:
        return _strict_problem(spec.get("schema"), "(root)")
    return None


def _openapi_problem(schema, where: str) -> str | None:
    if not isinstance(schema, dict) or schema.get("type") not in _OPENAPI_TYPES:
        return f"Invalid JSON payload: {where}.type: not one of {sorted(_OPENAPI_TYPES)}"
    if "additionalProperties" in schema:
        return f'Invalid JSON payload received. Unknown name "additionalProperties" at {where}'
    if schema["type"] == "OBJECT":
        props = schema.get("properties") or {}
        if not props:
            return f"{where}: properties should be non-empty for OBJECT type"
        for name, sub in props.items():
            problem = _openapi_problem(sub, f"{where}.properties[{name}]")
            if problem:
                return problem
    return None


def gemini_problem(request: dict, reject: bool, require: bool) -> str | None:
    schema = gemini_schema(request)
    if schema is None:
        return "this server requires generationConfig.responseSchema" if require else None
    if reject:
        return "Invalid JSON payload received. Unknown name \"responseSchema\" at 'generation_config'"
    return _openapi_problem(schema, "generation_config.response_schema")


def anthropic_problem(request: dict, reject: bool, require: bool) -> str | None:
    tool = anthropic_tool(request)
    if tool is None:
        return "this server requires the answer tool" if require else None
    if reject:
        return "tools: this model does not support tool use (input_schema)"
    if not _NAME.match(str(tool.get("name", ""))):
        return "tools.0.custom.name: String should match pattern '^[a-zA-Z0-9_-]{1,64}$'"
    if (tool.get("input_schema") or {}).get("type") != "object":
        return "tools.0.custom.input_schema.type: Input should be 'object'"
    choice = request.get("tool_choice") or {}
    thinking = (request.get("thinking") or {}).get("type") == "enabled"
    if thinking and choice.get("type") in ("any", "tool"):
        return "Thinking may not be enabled when tool_choice forces tool use."
    if choice.get("type") == "tool" and choice.get("name") != tool.get("name"):
        return f"tool_choice names tool {choice.get('name')!r}, which is not in tools"
    return None


def anthropic_tool_use(request: dict, text: str, block_id: str) -> dict | None:
    """The tool_use block for an answer `text` that is a JSON object, when the
    request offers the answer tool; None otherwise (the model wrote prose)."""
    tool = anthropic_tool(request)
    if tool is None:
        return None
    try:
        value = json.loads(text)
    except ValueError:
        return None
    if not isinstance(value, dict):
        return None
    return {"type": "tool_use", "id": block_id, "name": tool["name"], "input": value}
