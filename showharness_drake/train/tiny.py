"""A tiny randomly initialised checkpoint of the real architecture (Qwen3.5:
Gated DeltaNet and full-attention layers, a vision tower), to try the whole
fine-tuned loop offline in minutes: `showharness train --init-tiny FOLDER`,
then `showharness train --model FOLDER ...` (docs/finetune.md). It has learnt
nothing; its tokenizer is trained on the P_min prompts of every task."""

from __future__ import annotations

from pathlib import Path

TINY_RECENT = ["MV_FWD", "GRASP"]


def tiny_texts() -> list[str]:
    """What the tokenizer is trained on: each task's P_min text with the whole
    unit vocabulary, a few times over, and the units themselves."""
    from showharness_drake.agent.minimal_prompt import minimal_prompt
    from showharness_drake.data.export import unit_vocabulary
    from showharness_drake.tasks.registry import TASKS

    units = tuple(unit_vocabulary())
    prompts = [minimal_prompt(task.instruction, TINY_RECENT, units) for task in TASKS.values()]
    return prompts * 5 + list(units)


def write_tiny_model(folder: str | Path) -> Path:
    """Write the checkpoint into `folder` (new or empty)."""
    from showharness_drake.train.model import write_tiny_checkpoint
    return write_tiny_checkpoint(folder, tiny_texts())
