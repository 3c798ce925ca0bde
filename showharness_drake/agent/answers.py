"""Reading a controller's answer.

The contract is `{"decision": "ONE_ACTION", "reasoning": "..."}` plus fields
some plugins and settings add (resolve, learned, and stage_complete in the
stage_signal="field" option). Reasoning models often wrap it in
prose or markdown; `parse_answer` takes the first JSON object that has a
"decision", and when there is none it recovers the final unit named in the
prose. Anything else is a MalformedAnswer: the harness asks once more, then
falls back to a logged no-motion step.
"""

from __future__ import annotations

import dataclasses
import re

from showharness_drake.agent.backends.base import extract_json_object, parse_token


class MalformedAnswer(ValueError):
    def __init__(self, problem: str, text: str):
        self.problem = problem
        self.text = text
        super().__init__(problem)


@dataclasses.dataclass(frozen=True)
class ParsedAnswer:
    decision: str                     # a member of the alphabet
    reasoning: str
    wrist_visible: bool | None        # from `WRIST: YES/NO` (`NEAR:` with the AgentView alone)
    plan: tuple[str, ...]             # `PLAN: M1, M2, ...` members of the alphabet
    stage_complete: bool
    resolve: str | None
    from_prose: bool                  # recovered without a JSON object
    learned: dict = dataclasses.field(default_factory=dict)  # symbol -> what it did (setting D)


def _wrist(text: str) -> bool | None:
    m = re.search(r"(?:WRIST|NEAR)\s*:\s*(YES|NO)\b", text, re.IGNORECASE)
    return None if m is None else m.group(1).upper() == "YES"


def _plan(text: str, alphabet: tuple[str, ...]) -> tuple[str, ...]:
    m = re.search(r"PLAN\s*:\s*([A-Za-z0-9_,\s]+)", text)
    if not m:
        return ()
    moves = []
    for word in re.split(r"[,\s]+", m.group(1).strip()):
        token = parse_token(word, alphabet) if word else None
        if token is None:
            break
        moves.append(token)
    return tuple(moves)


def parse_answer(text: str, alphabet: tuple[str, ...]) -> ParsedAnswer:
    if text is None or not str(text).strip():
        raise MalformedAnswer("the answer was empty", text or "")
    text = str(text)
    obj = extract_json_object(text)
    if obj is not None and "decision" in obj:
        decision = parse_token(obj["decision"], alphabet)
        if decision is None:
            raise MalformedAnswer(
                f"decision {obj['decision']!r} is not one of {', '.join(alphabet)}", text)
        reasoning = str(obj.get("reasoning", ""))
        resolve = obj.get("resolve")
        learned = obj.get("learned")
        return ParsedAnswer(
            decision=decision, reasoning=reasoning,
            wrist_visible=_wrist(reasoning) if _wrist(reasoning) is not None else _wrist(text),
            plan=_plan(reasoning, alphabet) or _plan(text, alphabet),
            stage_complete=obj.get("stage_complete") is True,
            resolve=str(resolve).strip() if resolve not in (None, "", "null") else None,
            from_prose=False,
            learned=({str(k).strip(): str(v).strip()[:200] for k, v in learned.items()
                      if v is not None}   # a schema-decoded answer nulls the symbols it skips
                     if isinstance(learned, dict) else {}))
    # No JSON contract: a reasoning model's prose. Take the unit named after
    # its last "final"/"decision"/"answer", else the last unit it names; an
    # echo of the alphabet or a "not DONE yet" must not end the episode, so
    # DONE is only ever taken from the JSON contract.
    pattern = r"(?<![A-Za-z0-9_])(" + "|".join(re.escape(t) for t in
                                                sorted(alphabet, key=len, reverse=True)) + \
        r")(?![A-Za-z0-9_])"
    cue = None
    for cue in re.finditer(r"(final|decision|answer)", text, re.IGNORECASE):
        pass
    tail = re.findall(pattern, text[cue.end():]) if cue else []
    named = tail[:1] or re.findall(pattern, text)[-1:]
    if not named:
        raise MalformedAnswer(
            f'no JSON {{"decision": ...}} and no action from {", ".join(alphabet)} in the answer',
            text)
    if named[0] == "DONE":
        raise MalformedAnswer('DONE counts only inside the JSON contract {"decision": "DONE"}',
                              text)
    return ParsedAnswer(decision=named[0], reasoning=text.strip()[-500:],
                        wrist_visible=_wrist(text), plan=_plan(text, alphabet),
                        stage_complete=False, resolve=None, from_prose=True)


@dataclasses.dataclass(frozen=True)
class DualAnswer:
    """The two-arm joint form: one unit per arm, STILL for an idle arm."""

    left: str
    right: str
    reasoning: str


def parse_dual_answer(text: str, alphabet: tuple[str, ...]) -> DualAnswer:
    """`{"left": "MV_FWD", "right": "STILL", "reasoning": ...}` (STILL is always allowed)."""
    allowed = tuple(alphabet) + (("STILL",) if "STILL" not in alphabet else ())
    if text is None or not str(text).strip():
        raise MalformedAnswer("the answer was empty", text or "")
    obj = extract_json_object(str(text))
    if obj is not None and ("left" in obj or "right" in obj):
        units = {}
        for arm in ("left", "right"):
            if arm not in obj:
                raise MalformedAnswer(f'the joint form needs both "left" and "right", "{arm}" is missing', text)
            token = parse_token(obj[arm], allowed)
            if token is None:
                raise MalformedAnswer(f"{arm} arm: {obj[arm]!r} is not one of {', '.join(allowed)}", text)
            units[arm] = token
        return DualAnswer(units["left"], units["right"], str(obj.get("reasoning", "")))
    raise MalformedAnswer('no JSON {"left": ..., "right": ...} in the answer', str(text))


@dataclasses.dataclass
class AnswerTally:
    """The model calls and controller answers of one episode, as the CLI's
    final line and the eval rows report them."""

    model_calls: int = 0
    decisions: int = 0        # controller answers asked for
    valid: int = 0            # answers that met the contract at once
    repaired: int = 0         # answers that needed the repair request
    fallbacks: int = 0        # answers still invalid after it: no motion
    from_prose: int = 0       # valid answers recovered from prose

    def stats(self, usage) -> dict:
        return {"controller_decisions": self.decisions, "valid_answers": self.valid,
                "repaired_answers": self.repaired, "fallback_no_motion": self.fallbacks,
                "recovered_from_prose": self.from_prose, "model_calls": self.model_calls,
                "valid_answer_rate": self.valid / self.decisions if self.decisions else None,
                "usage": usage.summary()}
