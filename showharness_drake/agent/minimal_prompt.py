"""P_min: the minimal decision context of the fine-tuned mode (the paper's
appendix "Post-trained VLM prompt"): the instruction, the two views, the
recent moves and the action vocabulary; the answer is one unit token.
Optionally (Sec. 5.3, `train --condition-on`) one more line after the task:
the planner's current subtask instruction, or the task outline; without it
the text is the paper's P_min, byte for byte.

Training samples (the sft export) and the fine-tuned policy at inference
build their chat messages here, with the same function, so what the model
is trained on is exactly what it is asked later.
"""

from __future__ import annotations

from showharness_drake.agent.prompting import prompt_sections, prompt_text, render

HISTORY_LENGTH = 5        # the paper's action history keeps the five most recent actions
# The paper's P_min vocabulary; tasks that need ROTATE units or a two-arm rig's
# STILL append theirs.
BASE_ACTIONS = ("MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP", "MV_DOWN",
                "GRASP", "RELEASE", "DONE")
# The order the views are attached in: the reference (agent) view, then the wrist.
VIEW_ORDER = ("agentview", "wrist")
# What P_min may carry beyond the paper's text (the fine-tuned run records which).
CONDITIONS = ("none", "subtask", "outline")


def recent_moves(tokens_oldest_first: list[str], length: int = HISTORY_LENGTH) -> list[str]:
    """The last `length` executed units, newest first."""
    return list(reversed(list(tokens_oldest_first)[-length:])) if length > 0 else []


def condition_line(kind: str, text: str) -> str:
    """The conditioning line of `kind` (CONDITIONS) with `text`; empty for none."""
    if kind not in CONDITIONS:
        raise ValueError(f"unknown P_min condition {kind!r}; choose one of {CONDITIONS}")
    return "" if kind == "none" else render(prompt_sections("minimal_condition")[kind], {"text": text})


def minimal_prompt(task: str, recent: list[str], actions: tuple[str, ...] = BASE_ACTIONS,
                   condition: str = "") -> str:
    """The P_min text for one decision; `recent` is newest first, `condition`
    a condition_line (empty: the paper's text)."""
    return render(prompt_text("minimal"), {
        "task": task, "condition": condition,
        "recent_moves": ", ".join(recent) if recent else "none",
        "actions": ", ".join(actions)})


def minimal_messages(task: str, recent: list[str], num_images: int = len(VIEW_ORDER),
                     actions: tuple[str, ...] = BASE_ACTIONS, answer: str | None = None,
                     condition: str = "") -> list[dict]:
    """The chat messages in the multimodal conversation layout that
    transformers' chat templates, TRL and LLaMA-Factory read: one user turn
    with the images first (as `{"type": "image"}` slots, in VIEW_ORDER) and
    the P_min text, and with `answer` the assistant turn holding the unit."""
    content = [{"type": "image"} for _ in range(num_images)]
    content.append({"type": "text", "text": minimal_prompt(task, recent, actions, condition)})
    messages = [{"role": "user", "content": content}]
    if answer is not None:
        messages.append({"role": "assistant", "content": [{"type": "text", "text": answer}]})
    return messages
