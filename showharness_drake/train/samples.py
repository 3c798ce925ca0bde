"""Training samples: one per decision of a demonstration.

A sample is what the model sees at one decision (the instruction, the views in
VIEW_ORDER, the recent moves) and the unit the demonstrator executed. Two
sources give the same samples:

- episode folders (`showharness sim`, GUMI recordings), read through
  data.episodes; a successful episode whose last unit was not DONE gets a
  terminal DONE sample on its final frames, so the model learns to stop;
- the sft JSONL export (`showharness dataset export --format sft`, its layout
  in docs/datasets.md): one row per decision with `instruction`, `recent`,
  `answer`, `actions`, `episode` and `images` (paths relative to the file);
  a row with only {"messages", "images"} in minimal_messages' layout is read
  too, its task and recent moves taken back out of the P_min text.

Prompts are not stored: they are rebuilt with agent.minimal_prompt from the
task, the recent moves and the action list, the same call the ft policy
makes at inference.

With a condition (`train --condition-on`, Sec. 5.3) each sample also carries
the P_min line for it, from the episode folders (train/conditioning.py):
the subtask the demonstrator was on at that step, or the episode's outline.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from pathlib import Path

from showharness_drake.agent.minimal_prompt import (
    BASE_ACTIONS, HISTORY_LENGTH, VIEW_ORDER, minimal_messages, recent_moves)
from showharness_drake.data.episodes import EpisodeError, find_episodes
from showharness_drake.train.conditioning import MissingSubtask, episode_conditions


class DatasetError(ValueError):
    """The --data input cannot be turned into training samples."""


@dataclasses.dataclass(frozen=True)
class Sample:
    task: str                        # the instruction text
    recent: tuple[str, ...]          # executed units, newest first
    images: tuple[Path, ...]         # one frame per view, in VIEW_ORDER
    answer: str                      # the unit to predict
    episode: str                     # the group held-out splits keep together
    step_size: float | None = None   # metres the demonstrator moved by (a move of an episode)
    views: tuple[str, ...] = ()      # the camera of each image, in the same order
    condition: str = ""              # P_min's conditioning line (empty: none)

    def messages(self, actions: tuple[str, ...], with_answer: bool = True) -> list[dict]:
        return minimal_messages(self.task, list(self.recent), len(self.images), actions,
                                answer=self.answer if with_answer else None,
                                condition=self.condition)


@dataclasses.dataclass
class Dataset:
    samples: list[Sample]
    manifest: dict                   # sources, episode ids and content hashes
    listed_actions: frozenset = frozenset()   # the sft rows' `actions` lists

    @property
    def actions(self) -> tuple[str, ...]:
        """P_min's vocabulary, then every other unit the demonstrations use or
        their sft rows list (rotations, STILL, diagonals), in the vocabulary
        order the sft export uses."""
        from showharness_drake.data.export import unit_vocabulary
        used = {s.answer for s in self.samples} | self.listed_actions
        order = unit_vocabulary()
        extra = [w for w in order if w in used and w not in BASE_ACTIONS]
        extra += sorted(used - set(order) - set(BASE_ACTIONS))   # other spellings, stably
        return BASE_ACTIONS + tuple(extra)

    @property
    def views(self) -> tuple[str, ...]:
        """The camera views every sample shows (load_dataset made sure they agree)."""
        return self.samples[0].views

    def fingerprint(self) -> str:
        """sha256 over every sample in order (its text, views and each image's
        bytes) and the listed actions: the data's identity for --resume, the
        same wherever the folders are moved to."""
        digest, seen = hashlib.sha256(), {}
        for s in self.samples:
            key = [s.task, s.recent, s.answer, s.episode, s.views, s.step_size]
            # (Unconditioned samples keep the fingerprint they always had.)
            digest.update(json.dumps(key + [s.condition] if s.condition else key).encode())
            for image in s.images:
                if image not in seen:
                    try:
                        seen[image] = hashlib.sha256(image.read_bytes()).digest()
                    except OSError as e:
                        raise DatasetError(f"--data: cannot read the frame {image}: "
                                           f"{e.strerror}") from None
                digest.update(seen[image])
        digest.update(json.dumps(sorted(self.listed_actions)).encode())
        return digest.hexdigest()

    @property
    def move_step(self) -> float | None:
        """The demonstrations' usual translation step (the median over their
        moves): P_min asks for a unit alone, so the policy moves by the step
        it was shown. None when the data does not say (the sft JSONL)."""
        steps = sorted(s.step_size for s in self.samples if s.step_size)
        return steps[len(steps) // 2] if steps else None


def load_dataset(sources: list[str | Path], history_length: int = HISTORY_LENGTH,
                 successful_only: bool = True, condition_on: str = "none") -> Dataset:
    if not sources:
        raise DatasetError("--data: name at least one episode folder tree or sft JSONL file")
    samples, entries, listed = [], [], set()
    for source in sources:
        source = Path(source)
        if source.is_file() and source.suffix == ".jsonl":
            if condition_on != "none":
                raise DatasetError(f"--data {source}: --condition-on {condition_on} reads the "
                                   "subtasks from episode folders; an sft JSONL row carries none")
            found, entry = _from_jsonl(source, history_length)
            listed |= set(entry.pop("actions"))
        elif source.is_dir():
            try:                       # a damaged episode is named with its file and line
                found, entry = _from_episodes(source, history_length, successful_only,
                                              condition_on)
            except (EpisodeError, MissingSubtask) as e:
                raise DatasetError(f"--data {source}: {e}") from None
        else:
            raise DatasetError(f"--data {source}: not an episode folder tree or a .jsonl file")
        samples += found
        entries.append(entry)
    if not samples:
        raise DatasetError(f"--data: no training samples in {[str(s) for s in sources]}")
    _require_one_set_of_views(samples)
    return Dataset(samples, {"sources": entries, "samples": len(samples)}, frozenset(listed))


def _from_episodes(root: Path, history_length: int, successful_only: bool,
                   condition_on: str = "none"):
    episodes = find_episodes(root)
    samples, used, skipped = [], [], []
    for episode in episodes:
        if successful_only and episode.success is not True:
            skipped.append({"id": episode.id, "why": f"success={episode.success}"})
            continue
        views = [v for v in VIEW_ORDER if v in episode.views]
        if not views:
            raise DatasetError(f"--data {episode.path}: none of the views {list(VIEW_ORDER)} "
                               f"was recorded (cameras: {episode.views})")
        group = f"{root.name}/{episode.path.relative_to(root) if episode.path != root else episode.id}"
        conditions, stage_ends = episode_conditions(episode, condition_on)
        tokens: list[str] = []
        for index, row in enumerate(episode.steps):
            try:
                frames = tuple(episode.frame_path(row, v) for v in views)
            except KeyError as e:             # a step without a frame of one recorded view
                raise DatasetError(f"--data {e.args[0]}") from None
            recent = tuple(recent_moves(tokens, history_length))
            if index in stage_ends:           # the subtask before this step is complete here
                samples.append(Sample(episode.instruction, recent, frames, "DONE", group,
                                      views=tuple(views), condition=stage_ends[index]))
            samples.append(Sample(episode.instruction, recent, frames, row["token"], group,
                                  row.get("step_size") if row.get("kind") == "move" else None,
                                  tuple(views), conditions[index]))
            tokens.append(row["token"])
        final = [episode.final_frame_path(v) for v in views]
        if episode.success and (not tokens or tokens[-1] != "DONE") and all(final):
            samples.append(Sample(episode.instruction, tuple(recent_moves(tokens, history_length)),
                                  tuple(final), "DONE", group, views=tuple(views),
                                  condition=conditions[-1] if conditions else ""))
        used.append({"id": group, "steps": len(episode.steps), "success": episode.success,
                     "sha256": _file_sha256(episode.path / "steps.jsonl")})
    return samples, {"path": str(root), "kind": "episodes", "episodes": used, "skipped": skipped}


_TASK = re.compile(r"^Task: (.*)$", re.M)
_RECENT = re.compile(r"^Recent moves, newest first: (.*)$", re.M)


def _from_jsonl(path: Path, history_length: int):
    """sft rows. The prompt is rebuilt from the task and the recent moves (the
    row's `instruction` / `recent`, or read back out of its P_min text), so
    there is one prompt builder."""
    samples, listed = [], set()
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        where = f"--data {path} line {number}"
        try:
            row = json.loads(line)
            user, assistant = row["messages"]
            text = next(c["text"] for c in user["content"] if c["type"] == "text")
            answer = next(c["text"] for c in assistant["content"] if c["type"] == "text").strip()
            images = [path.parent / p for p in row["images"]]
        except (json.JSONDecodeError, KeyError, ValueError, TypeError, StopIteration) as e:
            raise DatasetError(f"{where}: not a {{'messages': [user, assistant], 'images': [...]}} "
                               f"row ({type(e).__name__}: {e})") from None
        if "instruction" in row and "recent" in row:
            instruction, moves = row["instruction"], list(row["recent"])
            answer = row.get("answer", answer)
            listed |= set(row.get("actions", ()))
        else:
            task, recent = _TASK.search(text), _RECENT.search(text)
            if not task or not recent:
                raise DatasetError(f"{where}: the user text is not a P_min prompt (no 'Task:' or "
                                   "'Recent moves' line)")
            instruction = task.group(1)
            moves = [] if recent.group(1) == "none" else recent.group(1).split(", ")
        slots = sum(1 for c in user["content"] if c["type"] == "image")
        if slots != len(images):
            raise DatasetError(f"{where}: {slots} image slots but {len(images)} image paths")
        # The export names each image's camera; a row without `views` has its
        # images in VIEW_ORDER, as minimal_messages lays them out.
        views = row.get("views", list(VIEW_ORDER[:len(images)]))
        if not isinstance(views, list) or len(views) != len(images):
            raise DatasetError(f"{where}: `views` {views!r} does not name one camera per image "
                               f"({len(images)} images)")
        missing = [str(p) for p in images if not p.is_file()]
        if missing:
            raise DatasetError(f"{where}: image file(s) not found: {missing}")
        sample = Sample(instruction, tuple(moves[:history_length]), tuple(images), answer,
                        row.get("episode", f"{path.name}#{number}"), views=tuple(views))
        samples.append(sample)
    return samples, {"path": str(path), "kind": "sft_jsonl", "rows": len(samples),
                     "episodes": sorted({s.episode for s in samples}),
                     "sha256": _file_sha256(path), "actions": sorted(listed)}


def _require_one_set_of_views(samples: list[Sample]) -> None:
    """The model is prompted with one fixed set of views at every decision
    (ft_config.json's `views`): samples that show other cameras, or none,
    would teach it prompts it is never given."""
    kinds: dict[tuple[str, ...], str] = {}
    for sample in samples:
        kinds.setdefault(sample.views, sample.episode)
    if len(kinds) > 1:
        each = "; ".join(f"episode {episode} shows {list(views) or 'no image'}"
                         for views, episode in kinds.items())
        raise DatasetError(f"--data: the samples disagree on the camera views ({each}); the model "
                           "is prompted with one set of views at every decision: train on "
                           "episodes recorded with the same cameras")
    if () in kinds:
        raise DatasetError(f"--data: no sample has an image; the model is prompted with the "
                           f"camera views (P_min: {', '.join(VIEW_ORDER)}) at every decision: "
                           "train on episodes recorded with those cameras or rows that carry "
                           "their images")


def split_by_episode(samples: list[Sample], holdout_fraction: float, seed: int):
    """(train, held_out): whole episodes are held out, so no held-out frame
    has a near-duplicate neighbour in training."""
    import random
    groups = sorted({s.episode for s in samples})
    count = round(len(groups) * holdout_fraction)
    if holdout_fraction > 0 and len(groups) >= 2:
        count = max(1, min(count, len(groups) - 1))
    else:
        count = 0
    held = set(random.Random(seed).sample(groups, count))
    return ([s for s in samples if s.episode not in held], [s for s in samples if s.episode in held])


def _file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()

