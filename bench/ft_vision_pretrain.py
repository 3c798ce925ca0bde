"""Pretraining the vision tower and projector on what the simulator knows
for free, before the unit training.

A randomly initialised tower learns almost nothing from the unit loss alone
(one answer token per sample, and a lookup on the recent moves already gets
most of them right), so the tiny models of docs/finetune.md barely read the
views. Here the tower (and its merger, the projector) first learns to
regress, from the merged vision tokens of every view, ground-truth positions
recorded with the demonstrations (e.g. the block and the plate relative to
the tool). The head is linear over the flattened tokens, so what is learnt
must sit in the tokens themselves, where the language model reads them; the
head is thrown away and the tower written into a new checkpoint folder that
`train` takes as its base model. An experiment of bench_ft_tiny.py
(--vision-pretrain-epochs), kept beside it.
"""

from __future__ import annotations

import dataclasses
import json
import random
import shutil
from pathlib import Path

import cv2
import torch

from showharness_drake.data.episodes import read_rgb
from showharness_drake.train.model import checkpoint_folder, load_base_model, load_processor
from showharness_drake.train.samples import split_by_episode


@dataclasses.dataclass(frozen=True)
class ViewTarget:
    """One decision's views (in VIEW_ORDER) and the numbers they should show."""
    images: tuple[Path, ...]
    target: tuple[float, ...]
    episode: str                     # held-out splits keep whole episodes together


def pretrain_vision(base: str | Path, out: str | Path, items: list[ViewTarget], image_size: int,
                    epochs: int, learning_rate: float = 1e-3, batch_size: int = 8,
                    holdout_fraction: float = 0.1, max_grad_norm: float = 1.0, seed: int = 0,
                    target_clip: float | None = None, log=print) -> list[dict]:
    """Train `base`'s vision tower and projector to regress each item's target
    (standardised) from its views; write the whole model, tokenizer and image
    processor to `out`. Returns one row per epoch: the training loss and the
    held-out mean squared error, both relative to predicting the mean (1.0),
    and the held-out root-mean-square error of each target value in the
    targets' own units (`held_out_rms`). `target_clip` clips every target
    value to [-clip, clip] first: the error then counts near zero (the tool
    close to the object), where the decisions that need precision are made."""
    if not items:
        raise ValueError("vision pretraining needs at least one (views, target) item")
    if len({len(i.target) for i in items}) != 1 or len({len(i.images) for i in items}) != 1:
        raise ValueError("every item needs the same number of views and of target values")
    if target_clip is not None and target_clip <= 0:
        raise ValueError(f"target_clip must be positive, got {target_clip}")
    train_items, held_out = split_by_episode(items, holdout_fraction, seed)
    folder = checkpoint_folder(str(base))
    processor = load_processor(folder, image_size)
    model = load_base_model(folder)
    visual = model.model.visual

    def target_of(batch: list[ViewTarget]) -> torch.Tensor:
        values = torch.tensor([i.target for i in batch], dtype=torch.float32)
        return values if target_clip is None else values.clamp(-target_clip, target_clip)

    targets = target_of(train_items)
    mean, std = targets.mean(0), targets.std(0).clamp_min(1e-6)
    # Decoded and resized once, not every epoch (resizing to the same size again is exact).
    by_item = {id(i): [cv2.resize(read_rgb(p), (image_size, image_size), interpolation=cv2.INTER_AREA)
                       for p in i.images] for i in items}

    def features(batch: list[ViewTarget]) -> torch.Tensor:
        encoded = processor.encode_views([im for i in batch for im in by_item[id(i)]])
        tokens = model.model.get_image_features(encoded["pixel_values"],
                                                encoded["image_grid_thw"]).pooler_output
        return torch.stack(tokens).reshape(len(batch), -1)      # [items, views * tokens * width]

    def standardised(batch: list[ViewTarget]) -> torch.Tensor:
        return (target_of(batch) - mean) / std

    torch.manual_seed(seed)
    with torch.no_grad():
        width = features(train_items[:1]).shape[1]
    head = torch.nn.Linear(width, len(items[0].target))
    for p in model.parameters():
        p.requires_grad_(False)
    for p in visual.parameters():
        p.requires_grad_(True)
    trainable = list(visual.parameters()) + list(head.parameters())
    optimizer = torch.optim.AdamW(trainable, lr=learning_rate)
    rows = []
    for epoch in range(1, epochs + 1):
        visual.train()
        order = list(range(len(train_items)))
        random.Random(seed * 100_003 + epoch).shuffle(order)
        loss_sum = 0.0
        for start in range(0, len(order), batch_size):
            batch = [train_items[j] for j in order[start:start + batch_size]]
            loss = torch.nn.functional.mse_loss(head(features(batch)), standardised(batch))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if max_grad_norm > 0:
                torch.nn.utils.clip_grad_norm_(trainable, max_grad_norm)
            optimizer.step()
            loss_sum += float(loss.detach()) * len(batch)
        row = {"epoch": epoch, "train_loss": loss_sum / len(train_items)}
        if held_out:
            visual.eval()
            with torch.no_grad():
                squared = sum(((head(features(held_out[k:k + batch_size]))
                                - standardised(held_out[k:k + batch_size])) ** 2).sum(0)
                              for k in range(0, len(held_out), batch_size))
            row["held_out_loss"] = float(squared.mean()) / len(held_out)
            row["held_out_rms"] = [round(float(x), 5)
                                   for x in (squared / len(held_out)).sqrt() * std]
        rows.append(row)
        log(f"vision pretraining epoch {epoch}: loss {row['train_loss']:.3f}"
            + (f", held-out {row['held_out_loss']:.3f}" if held_out else "")
            + " (1.0: the mean's)")
    out = Path(out)
    partial = out.with_name(out.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    model.save_pretrained(partial)
    processor.save(partial)
    (partial / "vision_pretrain.json").write_text(json.dumps(
        {"base": str(folder), "items": len(items), "train_items": len(train_items),
         "held_out_items": len(held_out), "image_size": image_size, "learning_rate": learning_rate,
         "target_clip": target_clip, "epochs": rows}, indent=1))
    shutil.rmtree(out, ignore_errors=True)
    partial.rename(out)                  # a checkpoint is there whole or not at all
    return rows
