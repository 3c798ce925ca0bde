"""DAgger-style relabelling: the fine-tuned policy drives, the oracle says at
every state it visits what it would do there, and each (state, oracle unit)
pair becomes an sft JSONL row (the layout `train --data` reads, written next
to the views it was shown), so the next round learns to recover from its own
mistakes rather than only from the demonstrations' states. An experiment of
bench_ft_tiny.py (--dagger-seeds), kept beside it.

The oracle tracks its own phase (approach, grasping, carry, released): that
stays true only while its gripper, turn and DONE units are the ones executed,
so those always go the oracle's way. Translations go the learner's way,
except for a share (`expert_share`, DAgger's beta) drawn at random that goes
the oracle's: a learner that only ever moves down would otherwise sit on the
table for the rest of the episode, and every label would be the same MV_UP.
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import cv2
import numpy as np

from showharness_drake.agent.minimal_prompt import minimal_messages, recent_moves
from showharness_drake.agent.policy import Decision, Observation, Policy


class RelabellingPolicy(Policy):
    name = "ft+oracle"
    privileged = True            # the oracle plans from simulator ground truth

    def __init__(self, learner, expert, labels: Path, episode: str, expert_share: float = 0.0,
                 seed: int = 0):
        """`labels`: the JSONL file rows are appended to; the views go to
        labels' folder / `episode` / STEP_VIEW.png."""
        if not 0 <= expert_share <= 1:
            raise ValueError(f"expert_share must be in [0, 1], got {expert_share}")
        self.learner, self.expert = learner, expert
        self.expert_share, self._rng = expert_share, random.Random(seed)
        self.labels, self.episode = Path(labels), episode
        self.frames = self.labels.parent / episode
        self.actions = tuple(learner.actions)
        self.history_length = learner.config["history_length"]
        self.relabelled = self.agreed = 0

    def attach_logs(self, call_log, event_log) -> None:
        self.learner.attach_logs(call_log, event_log)

    def reset(self, task: str, seed: int) -> None:
        self.learner.reset(task, seed)
        self.expert.reset(task, seed)

    def decide(self, observation: Observation) -> Decision:
        expert = self.expert.decide(observation)
        own = self.learner.decide(observation)
        self._write(observation, expert.actions[0].token)
        self.relabelled += 1
        self.agreed += own.actions[0].token == expert.actions[0].token
        learner_moves = self._rng.random() >= self.expert_share
        if own.actions[0].is_move and expert.actions[0].is_move and learner_moves:
            return own
        return expert

    def _write(self, observation: Observation, label: str) -> None:
        self.frames.mkdir(parents=True, exist_ok=True)
        images = []
        for view in self.learner.views:
            path = self.frames / f"{observation.step:04d}_{view}.png"
            rgb = np.asarray(observation.images[view])
            cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
            images.append(str(path.relative_to(self.labels.parent)))
        recent = recent_moves([h.action.token for h in observation.history], self.history_length)
        row = {"messages": minimal_messages(observation.task, recent, len(images), self.actions,
                                            answer=label),
               "images": images, "instruction": observation.task, "recent": recent,
               "answer": label, "actions": list(self.actions), "episode": self.episode}
        with open(self.labels, "a") as f:
            f.write(json.dumps(row) + "\n")
