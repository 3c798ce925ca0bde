"""Samples -> model inputs. The labels are the answer turn's tokens (the unit
and the end of the turn); every prompt and padding position is -100, so the
cross-entropy of eq. 5 covers the answer only."""

from __future__ import annotations

import torch

from showharness_drake.data.episodes import read_rgb
from showharness_drake.train.model import Processor
from showharness_drake.train.samples import DatasetError, Sample

IGNORE = -100


def encode_sample(processor: Processor, sample: Sample, actions: tuple[str, ...]) -> dict:
    try:
        images = [read_rgb(path) for path in sample.images]
    except FileNotFoundError as e:  # removed or not an image since the dataset was loaded
        raise DatasetError(f"{sample.episode}: {e}") from None
    prompt = processor.encode_prompt(sample.messages(actions, with_answer=False), images)
    answer = torch.tensor(processor.answer_ids(sample.answer))
    ids = prompt["input_ids"]
    prompt["input_ids"] = torch.cat([ids, answer])
    prompt["mm_token_type_ids"] = torch.cat([prompt["mm_token_type_ids"], torch.zeros_like(answer)])
    prompt["labels"] = torch.cat([torch.full_like(ids, IGNORE), answer])
    return prompt


def collate(encoded: list[dict], pad_token_id: int) -> dict:
    """Right-padded batch; causal attention never lets a real position see the
    padding after it."""
    length = max(e["input_ids"].numel() for e in encoded)

    def pad(key, value):
        return torch.stack([torch.nn.functional.pad(e[key], (0, length - e[key].numel()), value=value)
                            for e in encoded])

    batch = {"input_ids": pad("input_ids", pad_token_id), "labels": pad("labels", IGNORE),
             "mm_token_type_ids": pad("mm_token_type_ids", 0),
             "attention_mask": torch.stack([torch.nn.functional.pad(
                 torch.ones(e["input_ids"].numel(), dtype=torch.long),
                 (0, length - e["input_ids"].numel())) for e in encoded])}
    if "pixel_values" in encoded[0]:
        batch["pixel_values"] = torch.cat([e["pixel_values"] for e in encoded])
        batch["image_grid_thw"] = torch.cat([e["image_grid_thw"] for e in encoded])
    return batch


def answer_token_stats(logits: torch.Tensor, labels: torch.Tensor) -> tuple[int, int, int, int]:
    """(correct answer tokens, answer tokens, samples with every answer token
    right, samples): teacher-forced argmax accuracy."""
    predicted = logits[:, :-1].argmax(-1)
    target = labels[:, 1:]
    mask = target != IGNORE
    right = (predicted == target) & mask
    whole = (right | ~mask).all(dim=1)
    return int(right.sum()), int(mask.sum()), int(whole.sum()), int(labels.shape[0])
