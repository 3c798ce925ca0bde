"""Every training choice, defaulting to the paper's recipe (appendix "VLM
Fine-Tuning Details"): rank-64 LoRA on the language model's linear layers,
40 epochs, lr 1e-4, cosine schedule with 10 % warmup, bf16, 256 x 256 views,
effective batch 32. A YAML file (`--config`) sets any of them; flags win."""

# No `from __future__ import annotations`: pydrake's typed YAML loading reads
# the field types themselves.
import dataclasses
import re
from pathlib import Path

from showharness_drake.agent.minimal_prompt import CONDITIONS, HISTORY_LENGTH
from showharness_drake.config_errors import ConfigError, load_typed


# (low, low included, high, high included) of every numeric field: wide enough
# for any sensible run (the paper's lr is 1e-4, the tiny models' up to 5e-3),
# narrow enough that a slip (1e30, -1, NaN) is refused before anything loads.
# Integer bounds make an integer field.
RANGES = {
    "epochs": (0.0, False, 10_000.0, True),
    "max_steps": (0, True, 10_000_000, True),
    "learning_rate": (0.0, False, 0.1, True),
    "warmup_ratio": (0.0, True, 1.0, False),
    "weight_decay": (0.0, True, 1.0, True),
    "max_grad_norm": (0.0, True, 1000.0, True),
    "batch_size": (1, True, 1024, True),
    "grad_accum": (1, True, 4096, True),
    "lora_rank": (1, True, 1024, True),
    "lora_alpha": (1, True, 8192, True),
    "lora_dropout": (0.0, True, 1.0, False),
    "image_size": (32, True, 2048, True),
    "history_length": (0, True, 50, True),
    "holdout_fraction": (0.0, True, 1.0, False),
    "save_steps": (1, True, 10_000_000, True),
    "keep_checkpoints": (1, True, 1000, True),
    "seed": (0, True, 2**32 - 1, True),
}
RANGE_NOTES = {"max_steps": " (0: run the epochs)", "max_grad_norm": " (0: no clipping)"}


@dataclasses.dataclass
class TrainConfig:
    model: str = "Qwen/Qwen3.5-2B"     # a local checkpoint folder or a hub id in the local cache
    data: list[str] = dataclasses.field(default_factory=list)
    out: str = "runs/ft/run"
    epochs: float = 40.0
    max_steps: int = 0                 # > 0: stop after this many optimizer steps
    learning_rate: float = 1e-4
    warmup_ratio: float = 0.1
    weight_decay: float = 0.0
    max_grad_norm: float = 1.0         # clip the gradients' global norm (transformers' Trainer); 0: off
    batch_size: int = 4                # per forward pass
    grad_accum: int = 8                # effective batch = batch_size * grad_accum
    lora_rank: int = 64
    lora_alpha: int = 128
    lora_dropout: float = 0.05
    # Modules trained in full beside the adapter (peft's modules_to_save), e.g.
    # [lm_head] for a randomly initialised model, whose frozen random head
    # could never give a confident answer; none in the paper's recipe.
    modules_to_save: list[str] = dataclasses.field(default_factory=list)
    image_size: int = 256              # views are resized to image_size x image_size
    history_length: int = HISTORY_LENGTH
    # P_min's extra line (Sec. 5.3): none (the paper's P_min), the current
    # subtask, or the task outline; recorded in ft_config.json for inference.
    condition_on: str = "none"
    bf16: bool = True                  # on a GPU; CPU training runs in float32
    holdout_fraction: float = 0.1      # share of episodes held out for token accuracy
    successful_only: bool = True       # train on successful episodes only
    save_steps: int = 200              # checkpoint every N optimizer steps (and each epoch)
    keep_checkpoints: int = 2
    seed: int = 0
    device: str = "auto"               # auto | cpu | cuda | cuda:N

    def validate(self) -> None:
        """Every number in its range (RANGES), before any data or model loads."""
        for name, (low, low_in, high, high_in) in RANGES.items():
            value = getattr(self, name)
            interval = f"{'[' if low_in else '('}{_number(low)}, {_number(high)}{']' if high_in else ')'}"
            whole = isinstance(low, int) and isinstance(high, int)
            if isinstance(value, bool) or not isinstance(value, int if whole else (int, float)):
                raise ConfigError(f"train.{name}", f"must be {'an integer' if whole else 'a number'} "
                                                   f"in {interval}, got {value!r}")
            above = value >= low if low_in else value > low
            below = value <= high if high_in else value < high
            if not (above and below):          # NaN fails both comparisons, so it lands here too
                raise ConfigError(f"train.{name}", f"must be in {interval}{RANGE_NOTES.get(name, '')}, "
                                                   f"got {value}")
        if self.image_size % 32:
            raise ConfigError("train.image_size", f"must be a multiple of 32 (16 px patches merged "
                                                  f"2 x 2), got {self.image_size}")
        if self.condition_on not in CONDITIONS:
            raise ConfigError("train.condition_on", f"must be one of {', '.join(CONDITIONS)}, "
                                                    f"got {self.condition_on!r}")
        if not re.fullmatch(r"auto|cpu|cuda(:\d+)?", self.device):
            raise ConfigError("train.device", f"must be auto, cpu, cuda or cuda:N, got {self.device!r}")
        for name in ("model", "out"):
            if not getattr(self, name).strip():
                raise ConfigError(f"train.{name}", "must not be empty")

    @property
    def effective_batch(self) -> int:
        return self.batch_size * self.grad_accum


def _number(bound) -> str:
    return str(bound) if isinstance(bound, int) else f"{bound:g}"


def load_config(path: str | Path | None, overrides: dict) -> TrainConfig:
    """The YAML file's values (or the defaults), then every override that is not None."""
    config = load_typed(TrainConfig, Path(path), "train") if path else TrainConfig()
    for key, value in overrides.items():
        if value is not None:
            setattr(config, key, value)
    config.validate()
    return config
