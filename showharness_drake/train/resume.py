"""`--resume` continues a run only under the settings and the data it was
trained with, unless told otherwise, and then says so in the run's files.

A resumed run restores the adapter, AdamW's moments, the schedule and the
RNG states. Under another learning rate, other epochs (another schedule),
another LoRA shape or other samples it would quietly become a different run
that its folder still describes as the old one. So the command's
configuration is compared with the run's train_config.yaml, and its data
with the manifest's fingerprint (Dataset.fingerprint: every sample's text
and image bytes): a difference is refused with one error naming the fields,
unless `--accept-changes`, which goes on and records each change and the
step it took effect at in OUT/resumes.jsonl (train_config.yaml then holds
the new settings). Fields that change nothing the optimizer computes
(BOOKKEEPING, and the data's paths when its samples are the same) are said
and recorded, never refused.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from showharness_drake.config_errors import ConfigError, load_typed
from showharness_drake.train.config import TrainConfig
from showharness_drake.train.guards import TrainError

RESUMES = "resumes.jsonl"
BOOKKEEPING = ("out", "save_steps", "keep_checkpoints", "device")


def check_resume(out: Path, config: TrainConfig, fingerprint: str, step: int, accept: bool,
                 log=print) -> dict:
    """The record of this resume (for record_resume); raises TrainError when
    it changes the optimization and `accept` is false."""
    recorded, unreadable = _recorded_config(out)
    now = dataclasses.asdict(config)
    changes = {name: {"was": recorded[name], "now": value} for name, value in now.items()
               if name in recorded and recorded[name] != value}
    was_fingerprint = _recorded_fingerprint(out)
    same_samples = was_fingerprint == fingerprint
    if not same_samples:
        changes["data_fingerprint"] = {"was": was_fingerprint, "now": fingerprint}
    refused = [f"{name} {_short(change['was'])} -> {_short(change['now'])}"
               for name, change in changes.items()
               if name not in BOOKKEEPING + ("data", "data_fingerprint")]
    if not same_samples:
        refused.append("data (its samples differ: fingerprint "
                       f"{_short(was_fingerprint)} -> {_short(fingerprint)})")
    if unreadable:
        refused.insert(0, unreadable)
    noted = [f"{name} {_short(c['was'])} -> {_short(c['now'])}" for name, c in changes.items()
             if name in BOOKKEEPING or (name == "data" and same_samples)]
    if refused and not accept:
        raise TrainError(
            f"--resume: {out} was trained with other settings: {'; '.join(refused)}; a resumed "
            "run keeps its optimizer state and schedule, so it would quietly become another run: "
            "start a new run with another --out, resume with the recorded settings "
            f"({out / 'train_config.yaml'}), or pass --accept-changes to continue with these "
            f"and record them in {out / RESUMES}")
    if refused:
        log(f"resuming with changed settings (recorded in {out / RESUMES}): {'; '.join(refused)}")
    if noted:
        log(f"resuming with {'; '.join(noted)} (the same optimization)")
    return {"time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "step": step,
            "accepted_changes": bool(refused), "changes": changes,
            **({"unreadable": unreadable} if unreadable else {})}


def record_resume(out: Path, record: dict) -> None:
    with open(out / RESUMES, "a") as f:
        f.write(json.dumps(record) + "\n")


def _recorded_config(out: Path) -> tuple[dict, str | None]:
    """(the recorded fields, None), or ({}, why they cannot be read)."""
    path = out / "train_config.yaml"
    if not path.is_file():
        return {}, f"{path} is missing, so the run's settings are unknown"
    try:
        return dataclasses.asdict(load_typed(TrainConfig, path, "train")), None
    except ConfigError as e:
        return {}, f"{path} cannot be read back ({e})"


def _recorded_fingerprint(out: Path) -> str | None:
    try:
        return json.loads((out / "manifest.json").read_text()).get("fingerprint")
    except (OSError, ValueError, AttributeError):
        return None


def _short(value) -> str:
    """A fingerprint's first 12 digits; anything else as written."""
    if isinstance(value, str) and len(value) == 64:
        return value[:12]
    return "none recorded" if value is None else str(value)
