"""Every training choice, defaulting to the paper's recipe (appendix "VLM
Fine-Tuning Details"): rank-64 LoRA on the language model's linear layers,
40 epochs, lr 1e-4, cosine schedule with 10 % warmup, bf16, 256 x 256 views,
effective batch 32. A YAML file (`--config`) sets any of them; flags win."""

# No `from __future__ import annotations`: pydrake's typed YAML loading reads
# the field types themselves.
import dataclasses
from pathlib import Path

from showharness_drake.agent.minimal_prompt import HISTORY_LENGTH
from showharness_drake.config_errors import ConfigError, load_typed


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
    bf16: bool = True                  # on a GPU; CPU training runs in float32
    holdout_fraction: float = 0.1      # share of episodes held out for token accuracy
    successful_only: bool = True       # train on successful episodes only
    save_steps: int = 200              # checkpoint every N optimizer steps (and each epoch)
    keep_checkpoints: int = 2
    seed: int = 0
    device: str = "auto"               # auto | cpu | cuda | cuda:N

    def validate(self) -> None:
        positive = ("epochs", "learning_rate", "batch_size", "grad_accum", "lora_rank",
                    "lora_alpha", "image_size", "save_steps", "keep_checkpoints")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"train.{name}", f"must be > 0, got {getattr(self, name)}")
        for name in ("warmup_ratio", "holdout_fraction", "lora_dropout"):
            if not 0 <= getattr(self, name) < 1:
                raise ConfigError(f"train.{name}", f"must be in [0, 1), got {getattr(self, name)}")
        if self.image_size % 32:
            raise ConfigError("train.image_size", f"must be a multiple of 32 (16 px patches merged "
                                                  f"2 x 2), got {self.image_size}")
        if not self.max_grad_norm >= 0:
            raise ConfigError("train.max_grad_norm", f"must be >= 0 (0: no clipping), got {self.max_grad_norm}")
        if self.max_steps < 0 or self.history_length < 0:
            raise ConfigError("train.max_steps", "max_steps and history_length must be >= 0")

    @property
    def effective_batch(self) -> int:
        return self.batch_size * self.grad_accum


def load_config(path: str | Path | None, overrides: dict) -> TrainConfig:
    """The YAML file's values (or the defaults), then every override that is not None."""
    config = load_typed(TrainConfig, Path(path), "train") if path else TrainConfig()
    for key, value in overrides.items():
        if value is not None:
            setattr(config, key, value)
    config.validate()
    return config
