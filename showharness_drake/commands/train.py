"""`showharness train`: LoRA-train a small VLM on demonstrations (the ft policy)."""

from __future__ import annotations

import sys
from pathlib import Path

from showharness_drake.config_errors import ConfigError


# The flags of `showharness train`: each sets the TrainConfig field of the same
# name (its type and help here; its default, shown in --help, is the field's).
TRAIN_FLAGS = {
    "epochs": (float, "passes over the training samples"),
    "max_steps": (int, "> 0: stop after this many optimizer steps; 0: every epoch"),
    "learning_rate": (float, "the peak of the cosine schedule"),
    "warmup_ratio": (float, "share of the steps that warm the learning rate up"),
    "weight_decay": (float, "AdamW's weight decay"),
    "max_grad_norm": (float, "clip the gradients' global norm to this; 0: off"),
    "batch_size": (int, "samples per forward pass"),
    "grad_accum": (int, "forward passes per optimizer step (effective batch: batch size x this)"),
    "lora_rank": (int, "the LoRA adapter's rank"),
    "lora_alpha": (int, "LoRA's alpha (the adapter is scaled by alpha / rank)"),
    "lora_dropout": (float, "dropout on the LoRA layers"),
    "image_size": (int, "each view is resized to this square side (a multiple of 32)"),
    "history_length": (int, "the most recent units shown in the prompt"),
    "holdout_fraction": (float, "share of the episodes held out for the token accuracy"),
    "save_steps": (int, "a checkpoint every this many optimizer steps (and at each epoch)"),
    "keep_checkpoints": (int, "checkpoints kept in OUT/checkpoints"),
    "seed": (int, "seed of the hold-out split, the shuffling and the adapter's start"),
    "device": (str, "auto, cpu, cuda or cuda:N"),
}


def add_parser(sub) -> None:
    tr = sub.add_parser("train", help="LoRA-train a small VLM on demonstrations (the ft policy)",
                        description="Fine-tune a Qwen3.5 VLM to predict one unit per decision "
                                    "from P_min (defaults: the paper's recipe). Needs .[ft].")
    tr.add_argument("--data", action="append",
                    help="repeatable: an episode folder tree or an sft JSONL export")
    tr.add_argument("--model", help="base checkpoint: a local folder or a hub id already in the "
                                    "local cache (default Qwen/Qwen3.5-2B)")
    tr.add_argument("--out", help="run folder (default runs/ft/run)")
    tr.add_argument("--config", help="a YAML training config (fields of train/config.py); flags win")
    tr.add_argument("--resume", action="store_true",
                    help="continue from the newest checkpoint in --out, under the run's recorded "
                         "settings and data")
    tr.add_argument("--accept-changes", action="store_true",
                    help="with --resume: continue under settings or data that differ from the "
                         "run's, recording them in OUT/resumes.jsonl")
    tr.add_argument("--merge", action="store_true", help="also write OUT/merged: adapter folded in")
    tr.add_argument("--merge-only", action="store_true", help="merge the finished run in --out, no training")
    tr.add_argument("--no-bf16", action="store_true", help="train in float32 on a GPU too")
    tr.add_argument("--include-failed", action="store_true", help="also train on failed episodes")
    tr.add_argument("--init-tiny", metavar="FOLDER",
                    help="write a tiny randomly initialised checkpoint of the real architecture "
                         "into FOLDER (new or empty) and exit: a --model to try the whole loop "
                         "offline in minutes (docs/finetune.md)")
    tr.add_argument("--condition-on", choices=("subtask", "outline"), dest="condition_on",
                    help="P_min also carries the current subtask or the task outline (Sec. 5.3; "
                         "from the episodes' recorded subtasks, at inference from the planner; "
                         "default: none, or the --config file's)")
    from showharness_drake.train.config import TrainConfig      # no torch: a dataclass
    recipe = TrainConfig()
    # default None: a flag left out keeps the --config file's value.
    for name, (kind, text) in TRAIN_FLAGS.items():
        tr.add_argument(f"--{name.replace('_', '-')}", type=kind, dest=name,
                        help=f"{text} (default: {getattr(recipe, name)}, or the --config file's)")
    tr.set_defaults(func=cmd_train)


def cmd_train(args) -> int:
    from showharness_drake.train import FtUnavailableError, require_ft
    from showharness_drake.train.config import load_config

    if args.init_tiny:
        return init_tiny(args.init_tiny)
    try:
        require_ft()
        overrides = {name: getattr(args, name) for name in TRAIN_FLAGS}
        overrides.update(model=args.model, out=args.out, data=args.data,
                         bf16=False if args.no_bf16 else None,
                         successful_only=False if args.include_failed else None,
                         condition_on=args.condition_on)
        config = load_config(args.config, overrides)
        if args.accept_changes and not args.resume:
            raise ConfigError("--accept-changes", "only goes with --resume")
    except (ConfigError, FtUnavailableError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from showharness_drake.train.loop import DivergedError, TrainError, train
    from showharness_drake.train.merge import merge_adapter
    from showharness_drake.train.model import CheckpointError
    from showharness_drake.train.policy import FtModelError
    from showharness_drake.train.samples import DatasetError
    try:
        if args.merge_only:
            print(f"merged: {merge_adapter(config.out)}")
            return 0
        result = train(config, resume=args.resume, accept_changes=args.accept_changes)
        merged = merge_adapter(result.out) if args.merge else None
    except (DatasetError, CheckpointError, TrainError, FtModelError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except DivergedError as e:          # a failed run, not a bad command
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"\ninterrupted; continue with the same command and --resume "
              f"(checkpoints in {Path(config.out) / 'checkpoints'})", file=sys.stderr)
        return 130
    accuracy = (f" held_out_token_accuracy={100 * result.held_out_token_accuracy:.1f}%"
                if result.held_out_token_accuracy is not None else "")
    print(f"trained {result.steps} steps on {result.samples} samples in {result.seconds:.0f}s"
          f"{accuracy} -> {result.out}" + (f" (merged: {merged})" if merged else ""))
    return 0


def init_tiny(folder: str) -> int:
    from showharness_drake.durable import FolderError, check_writable_folder
    from showharness_drake.train import FtUnavailableError, require_ft

    path = Path(folder)
    try:
        require_ft()
        check_writable_folder(path, "--init-tiny")
        if path.is_dir() and any(path.iterdir()):
            raise FolderError(f"--init-tiny {path}: the folder is not empty; name a new one")
    except (FolderError, FtUnavailableError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from showharness_drake.train.tiny import write_tiny_model
    write_tiny_model(path)
    print(f"tiny random checkpoint -> {path}; train on it with: showharness train "
          f"--model {path} --data DATA --out RUN")
    return 0
