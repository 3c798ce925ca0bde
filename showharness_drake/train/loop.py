"""The training loop: LoRA on the language model, cross-entropy on the answer
tokens, AdamW with a cosine schedule and warmup, gradient accumulation to the
effective batch, checkpoints that resume exactly, held-out token accuracy
after every epoch, and a run folder that says everything about the run:

    OUT/adapter_model.safetensors, adapter_config.json   the LoRA adapter (peft)
    OUT/ft_config.json        what the ft policy needs: base model, actions, views, sizes
    OUT/train_config.yaml     the exact configuration
    OUT/manifest.json         the data: sources, episode ids, hashes, train/held-out split
    OUT/metrics.jsonl         one row per optimizer step and per epoch evaluation
    OUT/loss_curve.png        training loss and held-out token accuracy
    OUT/checkpoints/step-N/   adapter + optimizer, scheduler, RNG and loop state
"""

from __future__ import annotations

import dataclasses
import json
import math
import random
import shutil
import time
from pathlib import Path

import numpy as np
import torch
from transformers import get_cosine_schedule_with_warmup

from pydrake.common.yaml import yaml_dump
from showharness_drake.durable import strict_json
from showharness_drake.progress_bar import progress_bar
from showharness_drake.train.collate import answer_token_stats, collate, encode_sample
from showharness_drake.train.config import TrainConfig
from showharness_drake.train.guards import (DivergedError, NonFinite, TrainError, diverged_message,
                                            require_finite_loss, require_finite_norm,
                                            require_finite_state)
from showharness_drake.train.model import (add_lora, checkpoint_folder, load_base_model,
                                           load_processor, parameter_counts)
from showharness_drake.train.resume import check_resume, record_resume
from showharness_drake.train.samples import load_dataset, split_by_episode

FT_CONFIG = "ft_config.json"


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


@dataclasses.dataclass
class TrainResult:
    out: Path
    steps: int
    samples: int
    held_out: int
    seconds: float
    trainable: int
    total: int
    final_loss: float | None
    held_out_token_accuracy: float | None
    held_out_unit_accuracy: float | None


def train(config: TrainConfig, resume: bool = False, log=print, on_step=None,
          accept_changes: bool = False) -> TrainResult:
    """Train (or, with `resume`, continue from the newest checkpoint in
    OUT/checkpoints, under the run's recorded settings and data unless
    `accept_changes`: train/resume.py). `on_step(row)` is called after every
    optimizer step, once its checkpoint (if any) is on disk. A non-finite
    loss, gradient or weight raises DivergedError (train/guards.py)."""
    start = time.perf_counter()
    config.validate()
    out = Path(config.out)
    checkpoints = out / "checkpoints"
    existing = (out / "metrics.jsonl").exists() or _latest(checkpoints) is not None
    if existing and not resume:
        raise TrainError(f"--out {out} already holds a run; pass --resume to continue it "
                         "or choose another --out")
    dataset = load_dataset(config.data, config.history_length, config.successful_only,
                           config.condition_on)
    fingerprint = dataset.fingerprint()
    found = _checkpoint_steps(checkpoints)
    change_record = (check_resume(out, config, fingerprint, found[-1][0] if found else 0,
                                  accept_changes, log) if existing else None)
    train_set, held_out = split_by_episode(dataset.samples, config.holdout_fraction, config.seed)
    actions = dataset.actions
    device = pick_device(config.device)
    autocast = config.bf16 and device.type == "cuda"

    base = str(checkpoint_folder(config.model).resolve())
    processor = load_processor(base, config.image_size)
    torch.manual_seed(config.seed)             # the adapter's initial weights, dropout masks
    model = add_lora(load_base_model(base, device=device), config.lora_rank, config.lora_alpha,
                     config.lora_dropout, config.modules_to_save)
    trainable, total = parameter_counts(model)
    log(f"trainable parameters: {trainable:,} of {total:,} ({100 * trainable / total:.2f} %)")
    log(f"samples: {len(train_set)} train, {len(held_out)} held out "
        f"({len({s.episode for s in held_out})} episodes); actions: {', '.join(actions)}")

    per_epoch = math.ceil(len(train_set) / config.effective_batch)
    total_steps = config.max_steps or math.ceil(config.epochs * per_epoch)
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad],
                                  lr=config.learning_rate, weight_decay=config.weight_decay)
    scheduler = get_cosine_schedule_with_warmup(optimizer, round(config.warmup_ratio * total_steps),
                                                total_steps)
    step = 0
    if existing:
        if _latest(checkpoints):
            step = _load_state(_latest(checkpoints), model, optimizer, scheduler)
        _drop_rows_after(out / "metrics.jsonl", step)
        log(f"resumed from {_latest(checkpoints) or 'no checkpoint (the start)'} at step {step} "
            f"of {total_steps}")
    out.mkdir(parents=True, exist_ok=True)
    _write_run_files(out, config, dataset, fingerprint, train_set, held_out, actions, base, processor)
    if change_record is not None:
        record_resume(out, change_record)
    with open(out / "metrics.jsonl", "a", buffering=1) as metrics:
        step, last_loss, evaluation = _steps(config, model, processor, optimizer, scheduler,
                                             train_set, held_out, actions, device, autocast, step,
                                             total_steps, per_epoch, metrics, checkpoints, on_step)
    try:
        require_finite_state(model)
    except NonFinite as e:
        raise DivergedError(_diverged(config, step, total_steps, e, checkpoints)) from None
    model.save_pretrained(out)
    plot_metrics(out / "metrics.jsonl", out / "loss_curve.png")
    return TrainResult(out, step, len(train_set), len(held_out), time.perf_counter() - start,
                       trainable, total, last_loss, evaluation.get("token_accuracy"),
                       evaluation.get("unit_accuracy"))


def _diverged(config, step, total_steps, error, checkpoints) -> str:
    return diverged_message(step, total_steps, str(error), _latest(checkpoints),
                            config.learning_rate, config.max_grad_norm)


def _steps(config, model, processor, optimizer, scheduler, train_set, held_out, actions, device,
           autocast, step, total_steps, per_epoch, metrics, checkpoints, on_step):
    """The optimizer steps from `step` to `total_steps`: (step, last loss, last evaluation)."""
    encode = lambda s: encode_sample(processor, s, actions)
    pad = processor.pad_token_id
    model.train()
    # A bar on a terminal, a line every 10 s in a log: a long run is never silent.
    bar = progress_bar(total=total_steps, initial=step, desc="train", unit="step")
    last_loss, evaluation = None, {}
    try:
        while step < total_steps:
            at = step + 1
            epoch, position = divmod(step, per_epoch)
            order = _epoch_order(len(train_set), config.seed, epoch)
            chunk = order[position * config.effective_batch:(position + 1) * config.effective_batch]
            optimizer.zero_grad(set_to_none=True)
            loss_sum, weight_sum = 0.0, 0
            # Each micro-batch is weighted by its answer tokens, so the step's loss
            # is the mean over the effective batch's answer tokens.
            micro = [chunk[i:i + config.batch_size] for i in range(0, len(chunk), config.batch_size)]
            tokens = [sum(len(processor.answer_ids(train_set[j].answer)) for j in m) for m in micro]
            for number, (indices, count) in enumerate(zip(micro, tokens), 1):
                batch = collate([encode(train_set[j]) for j in indices], pad)
                batch = {k: v.to(device) for k, v in batch.items()}
                with torch.autocast(device.type, dtype=torch.bfloat16, enabled=autocast):
                    loss = model(**batch).loss
                value = float(loss.detach())
                require_finite_loss(value, number, [train_set[j].episode for j in indices])
                (loss * count / sum(tokens)).backward()
                loss_sum += value * count
                weight_sum += count
            grad_norm = clipped_step(model, optimizer, config.max_grad_norm)
            scheduler.step()
            step += 1
            epoch_end = step % per_epoch == 0 or step == total_steps
            save = epoch_end or step % config.save_steps == 0
            if save:                # checked before anything of the step is written
                require_finite_state(model, optimizer)
            last_loss = loss_sum / weight_sum
            row = {"step": step, "epoch": step / per_epoch, "loss": last_loss,
                   "lr": scheduler.get_last_lr()[0], "grad_norm": grad_norm}
            metrics.write(strict_json(row) + "\n")
            bar.set_postfix(loss=f"{last_loss:.4f}", epoch=f"{step / per_epoch:.2f}")
            bar.update(1)        # after the postfix: a log line shows this step's loss
            if epoch_end and held_out:
                evaluation = evaluate(model, processor, held_out, actions, config.batch_size, device,
                                      autocast)
                model.train()
                evaluation = {"step": step, "epoch": step / per_epoch, **evaluation}
                metrics.write(strict_json(evaluation) + "\n")
                bar.write(f"epoch {step / per_epoch:.2f}: held-out token accuracy "
                          f"{100 * evaluation['token_accuracy']:.1f} %, unit accuracy "
                          f"{100 * evaluation['unit_accuracy']:.1f} %, loss {evaluation['loss']:.4f}")
            if save:
                _save_state(checkpoints / f"step-{step}", model, optimizer, scheduler, step)
                _prune(checkpoints, config.keep_checkpoints)
            if on_step:
                on_step(row)
    except NonFinite as e:
        raise DivergedError(_diverged(config, at, total_steps, e, checkpoints)) from None
    finally:
        bar.close()
    return step, last_loss, evaluation


def clipped_step(model, optimizer, max_grad_norm: float) -> float:
    """One optimizer step with the gradients' global norm clipped to
    `max_grad_norm` (0: not clipped); returns the norm before clipping. The
    optimizer then never sees a gradient longer than that: one huge-loss
    batch cannot fill AdamW's moments with its own direction for the next
    tens of steps (unclipped, two runs of docs/finetune.md collapsed to one
    unit for every input mid-training). A non-finite norm raises NonFinite
    and the weights stay as they were."""
    parameters = [p for p in model.parameters() if p.requires_grad and p.grad is not None]
    if max_grad_norm > 0:
        norm = torch.nn.utils.clip_grad_norm_(parameters, max_grad_norm)
    else:
        norm = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(p.grad) for p in parameters]))
    require_finite_norm(norm)       # before the step: a NaN gradient never reaches the weights
    optimizer.step()
    return float(norm)


@torch.no_grad()
def evaluate(model, processor, samples, actions, batch_size, device, autocast) -> dict:
    """Teacher-forced accuracy on the answer tokens, and the share of samples
    whose every answer token is the argmax."""
    model.eval()
    right = tokens = whole = count = 0
    loss_sum = 0.0
    for i in range(0, len(samples), batch_size):
        encoded = [encode_sample(processor, s, actions) for s in samples[i:i + batch_size]]
        batch = {k: v.to(device) for k, v in collate(encoded, processor.pad_token_id).items()}
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=autocast):
            output = model(**batch)
        r, t, w, c = answer_token_stats(output.logits, batch["labels"])
        right, tokens, whole, count = right + r, tokens + t, whole + w, count + c
        loss_sum += float(output.loss) * t
    return {"token_accuracy": right / tokens, "unit_accuracy": whole / count,
            "loss": loss_sum / tokens, "held_out_samples": count}


def _epoch_order(n: int, seed: int, epoch: int) -> list[int]:
    """The sample order of an epoch, a function of (seed, epoch) alone, so a
    resumed run sees the batches the uninterrupted run would have."""
    order = list(range(n))
    random.Random(seed * 100_003 + epoch).shuffle(order)
    return order


def _write_run_files(out, config, dataset, fingerprint, train_set, held_out, actions, base,
                     processor) -> None:
    (out / "train_config.yaml").write_text(yaml_dump(dataclasses.asdict(config)))
    manifest = dict(dataset.manifest, fingerprint=fingerprint, train_samples=len(train_set),
                    held_out_samples=len(held_out),
                    held_out_episodes=sorted({s.episode for s in held_out}))
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    (out / FT_CONFIG).write_text(json.dumps({
        "base_model": base, "actions": list(actions), "views": list(dataset.views),
        "image_size": config.image_size, "history_length": config.history_length,
        "move_step": dataset.move_step, "condition_on": config.condition_on}, indent=1))
    processor.save(out)


def _save_state(folder: Path, model, optimizer, scheduler, step: int) -> None:
    partial = folder.with_name(folder.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    model.save_pretrained(partial)
    torch.save({"optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
                "step": step, "torch_rng": torch.get_rng_state(),
                "numpy_rng": np.random.get_state(), "python_rng": random.getstate()},
               partial / "trainer_state.pt")
    shutil.rmtree(folder, ignore_errors=True)
    partial.rename(folder)          # a checkpoint is there whole or not at all


def _load_state(folder: Path, model, optimizer, scheduler) -> int:
    from peft import set_peft_model_state_dict
    from safetensors.torch import load_file
    set_peft_model_state_dict(model, load_file(folder / "adapter_model.safetensors"))
    state = torch.load(folder / "trainer_state.pt", weights_only=False)
    optimizer.load_state_dict(state["optimizer"])
    scheduler.load_state_dict(state["scheduler"])
    torch.set_rng_state(state["torch_rng"])
    np.random.set_state(state["numpy_rng"])
    random.setstate(state["python_rng"])
    return state["step"]


def _drop_rows_after(metrics: Path, step: int) -> None:
    """Rows of steps after the checkpoint (a run killed between two
    checkpoints) are redone by the resumed run."""
    if metrics.exists():
        rows = [line for line in metrics.read_text().splitlines()
                if line.strip() and json.loads(line)["step"] <= step]
        metrics.write_text("".join(line + "\n" for line in rows))


def _checkpoint_steps(checkpoints: Path) -> list[tuple[int, Path]]:
    if not checkpoints.is_dir():
        return []
    return sorted((int(p.name.split("-")[1]), p) for p in checkpoints.glob("step-*")
                  if p.name.split("-")[1].isdigit() and (p / "trainer_state.pt").is_file())


def _latest(checkpoints: Path) -> Path | None:
    found = _checkpoint_steps(checkpoints)
    return found[-1][1] if found else None


def _prune(checkpoints: Path, keep: int) -> None:
    for _, path in _checkpoint_steps(checkpoints)[:-keep]:
        shutil.rmtree(path)


def plot_metrics(metrics_path: Path, png: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [json.loads(line) for line in metrics_path.read_text().splitlines() if line.strip()]
    steps = [r for r in rows if "loss" in r and "token_accuracy" not in r]
    evals = [r for r in rows if "token_accuracy" in r]
    fig, loss_axis = plt.subplots(figsize=(7, 4))
    loss_axis.plot([r["epoch"] for r in steps], [r["loss"] for r in steps], label="train loss")
    loss_axis.set_xlabel("epoch")
    loss_axis.set_ylabel("cross-entropy on the answer tokens")
    loss_axis.set_yscale("log")
    if evals:
        accuracy_axis = loss_axis.twinx()
        accuracy_axis.plot([r["epoch"] for r in evals], [r["token_accuracy"] for r in evals],
                           "o-", color="tab:green", label="held-out token accuracy")
        accuracy_axis.set_ylim(0, 1)
        accuracy_axis.set_ylabel("held-out token accuracy")
        accuracy_axis.legend(loc="center right")
    loss_axis.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
