"""Training stops at the first non-finite number, and nothing non-finite is
ever written.

A learning rate far too high (or one bad batch) turns the loss or the
gradients into inf/NaN; AdamW then writes NaN into every adapter weight and
the run would go on, save an all-NaN adapter and exit 0. Here the loss of
every micro-batch and the gradients' global norm are checked before the
optimizer steps, and every tensor of an adapter or checkpoint before it is
written: the run stops with an error naming the step, and the last good
checkpoint stays as it was.
"""

from __future__ import annotations

import math

import torch


class TrainError(ValueError):
    """The run cannot start as asked (an existing run with other settings, ...)."""


class DivergedError(RuntimeError):
    """Training met a non-finite loss, gradient or weight and stopped."""


class NonFinite(Exception):
    """Raised at the check itself; the loop adds the step and what to do."""


def require_finite_loss(value: float, micro: int, episodes: list[str]) -> None:
    if not math.isfinite(value):
        raise NonFinite(f"the loss of micro-batch {micro} is {value} (samples of "
                        f"{', '.join(sorted(set(episodes)))})")


def require_finite_norm(norm: torch.Tensor) -> None:
    if not torch.isfinite(norm):
        raise NonFinite(f"the gradients' global norm is {float(norm)}")


def non_finite(tensors: dict) -> list[str]:
    """Names of the tensors (nested dicts and lists walked) holding inf or NaN."""
    found, pending = [], list(tensors.items())
    while pending:
        name, value = pending.pop()
        if isinstance(value, torch.Tensor):
            if value.is_floating_point() and not torch.isfinite(value).all():
                found.append(str(name))
        elif isinstance(value, dict):
            pending += [(f"{name}.{k}", v) for k, v in value.items()]
        elif isinstance(value, (list, tuple)):
            pending += [(f"{name}[{i}]", v) for i, v in enumerate(value)]
    return sorted(found)


def require_finite_state(model, optimizer=None) -> None:
    """Before a save: the adapter's tensors (what save_pretrained writes) and,
    for a checkpoint, the optimizer's moments."""
    from peft import get_peft_model_state_dict
    bad = non_finite(get_peft_model_state_dict(model))
    if optimizer is not None:
        bad += non_finite({"optimizer": optimizer.state_dict()["state"]})
    if bad:
        raise NonFinite(f"{len(bad)} tensor(s) to be saved hold inf or NaN (e.g. {bad[0]})")


def diverged_message(step: int, total: int, what: str, last_good, learning_rate: float,
                     max_grad_norm: float) -> str:
    kept = (f"the last good checkpoint, {last_good}, is kept" if last_good
            else "no checkpoint had been written")
    clip = f"--max-grad-norm (now {max_grad_norm:g})" if max_grad_norm else "--max-grad-norm 1"
    return (f"training stopped at step {step} of {total}: {what}; nothing of this step was "
            f"saved and {kept}; lower --learning-rate (now {learning_rate:g}) or use {clip}, "
            f"in a new --out or with --resume --accept-changes")
