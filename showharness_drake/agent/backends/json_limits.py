"""JSON from a model server, or inside a model's answer, with its nesting bounded.

json.loads recurses once per level: a body of 100 000 brackets raises
RecursionError (no ValueError, so it passed every `except ValueError`), and
an object a little under Python's limit still breaks each recursive walk
after it (redaction, the records' encoder). No provider nests its answers
more than a dozen levels, so anything deeper than MAX_DEPTH is refused as
not an answer.
"""

from __future__ import annotations

import json

MAX_DEPTH = 64


class TooDeepError(ValueError):
    """The JSON nests deeper than MAX_DEPTH (or than the decoder can go)."""


def loads(data: str | bytes):
    """json.loads, refusing with TooDeepError a document deeper than MAX_DEPTH."""
    try:
        value = json.loads(data)
    except RecursionError:
        raise TooDeepError(f"is JSON nested deeper than {MAX_DEPTH} levels") from None
    check_depth(value)
    return value


def check_depth(value) -> None:
    """TooDeepError if decoded JSON `value` nests deeper than MAX_DEPTH (iterative)."""
    pending = [(value, 1)] if isinstance(value, (dict, list)) else []
    while pending:
        item, depth = pending.pop()
        children = item.values() if isinstance(item, dict) else item
        if depth > MAX_DEPTH:
            raise TooDeepError(f"is JSON nested deeper than {MAX_DEPTH} levels")
        pending.extend((child, depth + 1) for child in children
                       if isinstance(child, (dict, list)))
