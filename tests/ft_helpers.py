"""Shared pieces of the fine-tuned-mode tests: real oracle demonstrations
recorded in Drake, and a tiny randomly initialised Qwen3.5 checkpoint."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")   # two threads on two shared cores: 5-30x slower

import torch  # noqa: E402

torch.set_num_threads(1)

from showharness_drake.agent.minimal_prompt import BASE_ACTIONS, minimal_prompt  # noqa: E402
from showharness_drake.episode import run_episode  # noqa: E402
from showharness_drake.policy_registry import make_policy  # noqa: E402
from showharness_drake.protocol import EpisodeProtocol  # noqa: E402
from showharness_drake.tasks import get_task  # noqa: E402
from showharness_drake.train.config import TrainConfig  # noqa: E402
from showharness_drake.train.model import write_tiny_checkpoint  # noqa: E402
from showharness_drake.tasks.trial import prepare_trial

TASK = "block_to_plate"
EXTRA_UNITS = ("ROTATE_CCW", "ROTATE_CW")


def record_demos(scenario, root, seeds):
    """Oracle demonstrations as `dataset collect` records them: stopped at
    the first success (no DONE row; the samples add the terminal DONE)."""
    task = get_task(TASK)
    for seed in seeds:
        trial = prepare_trial(scenario, task, seed=seed)
        result = run_episode(trial, make_policy("oracle", trial), root / f"seed{seed}",
                             protocol=EpisodeProtocol.STOP_ON_SUCCESS)
        assert result.success
    return root


def tiny_checkpoint(folder, **sizes):
    """A tokenizer trained on P_min texts of the task, and a tiny model."""
    instruction = get_task(TASK).instruction
    texts = [minimal_prompt(instruction, ["MV_FWD", "GRASP"], BASE_ACTIONS + EXTRA_UNITS)] * 20
    return write_tiny_checkpoint(folder, texts + list(BASE_ACTIONS + EXTRA_UNITS), **sizes)


def tiny_config(model, data, out, **changes):
    base = dict(model=str(model), data=[str(d) for d in data], out=str(out), epochs=1,
                batch_size=4, grad_accum=2, lora_rank=8, lora_alpha=16, lora_dropout=0.0,
                image_size=64, holdout_fraction=0.5, save_steps=100)
    base.update(changes)
    return TrainConfig(**base)
