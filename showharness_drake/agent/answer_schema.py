"""The output contract as a JSON schema, for structured decoding.

The paper's default route decodes the controller's answer under the output
contract. The schema is read off the contract the prompt shows (its JSON
example, `{"decision":"ONE_ACTION","reasoning":"...",...}`), so the two can
never disagree: a field whose example is ONE_ACTION may take only the units
allowed this step, a string stays a string, false a boolean, null a string
or null, `{}` ("learned", setting D) an object keyed by the move symbols, a
nested object or a one-example list the same inside.
Every field is required and no other is allowed (OpenAI's strict mode wants
both). The backends turn it into each provider's wire form; answers.py still
reads the reply, so a provider that ignores the schema falls back to the
prompt's contract and the repair request.
"""

from __future__ import annotations

from showharness_drake.agent.backends.base import extract_json_object

# The word the contract's example object writes where one unit of the alphabet goes.
UNIT_PLACEHOLDER = "ONE_ACTION"


def contract_schema(contract: str, units: tuple[str, ...],
                    note_keys: tuple[str, ...] = ()) -> dict:
    """The JSON schema of the contract text's example object. `units`: what a
    ONE_ACTION field may be; `note_keys`: the keys of a `{}` field (the move
    symbols setting D records notes on), each a string or null."""
    example = extract_json_object(contract)
    if not example:
        raise ValueError("the output contract shows no JSON example to build a schema from")
    properties = {name: _field(value, units, note_keys) for name, value in example.items()}
    return _object(properties)


def _object(properties: dict) -> dict:
    return {"type": "object", "properties": properties, "required": list(properties),
            "additionalProperties": False}


def _field(value, units: tuple[str, ...], note_keys: tuple[str, ...]) -> dict:
    if value == UNIT_PLACEHOLDER:
        return {"type": "string", "enum": list(units)}
    if isinstance(value, bool):
        return {"type": "boolean"}
    if isinstance(value, str):
        return {"type": "string"}
    if value is None:
        return {"type": ["string", "null"]}
    if isinstance(value, dict) and not value:
        return _object({key: {"type": ["string", "null"]} for key in note_keys})
    if isinstance(value, dict):     # a nested block (e.g. one per arm): the same rules inside
        return _object({name: _field(v, units, note_keys) for name, v in value.items()})
    if isinstance(value, list) and len(value) == 1:   # a list of what its one example is
        return {"type": "array", "items": _field(value[0], units, note_keys)}
    raise ValueError(f"the output contract's example value {value!r} has no schema form")
