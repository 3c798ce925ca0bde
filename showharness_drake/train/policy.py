"""The `ft` policy: a fine-tuned Qwen3.5 (base + LoRA adapter, or a merged
model) loaded in process that picks each unit by exact scoring of every
allowed unit (or, with decoding="trie", greedy decoding restricted to the
units' token sequences; with decoding="sample", a draw from the scored units'
probabilities) from P_min, built with the same minimal_messages call
as the training samples. It always returns a valid unit, and logs the
candidates' probabilities to calls.jsonl. A run trained with a condition
(ft_config.json `condition_on`, train/conditioning.py) gets the same P_min
line at inference, from a planner backend; a run without one never calls
a planner."""

from __future__ import annotations

import json
import time
from functools import lru_cache
from pathlib import Path

import numpy as np

from showharness_drake.actions import parse_action
from showharness_drake.agent.minimal_prompt import minimal_messages, recent_moves
from showharness_drake.agent.policy import Decision, Observation, Policy, PolicyError, pixel_sha256

FT_CONFIG = "ft_config.json"
# exact scoring of every unit, the most probable taken | greedy within the units'
# trie | exact scoring, the unit drawn from the probabilities (seeded per episode)
DECODINGS = ("score", "trie", "sample")
# At most this many stages completed by DONE within one decision.
MAX_STAGE_DONES = 6


class FtModelError(ValueError):
    """--model-path does not hold a fine-tuned run (or a merged one)."""


def read_ft_config(path: str | Path) -> dict:
    """The run's ft_config.json; checked without loading torch."""
    path = Path(path)
    config = path / FT_CONFIG
    if not config.is_file():
        raise FtModelError(f"--model-path {path}: no {FT_CONFIG} there; pass the --out folder of "
                           "`showharness train` (or its merged/ folder)")
    return json.loads(config.read_text())


@lru_cache(maxsize=2)
def _load(path: str, device: str):
    """(model, processor), shared by every episode of a process (eval trials)."""
    import torch
    from showharness_drake.train import require_ft
    require_ft()
    from showharness_drake.train.loop import pick_device
    from showharness_drake.train.model import load_base_model, load_processor
    config = read_ft_config(path)
    folder = Path(path)
    target = pick_device(device)
    dtype = torch.bfloat16 if target.type == "cuda" else torch.float32
    if (folder / "adapter_config.json").is_file():
        from peft import PeftModel
        model = PeftModel.from_pretrained(load_base_model(config["base_model"], dtype, target), folder)
    else:                                      # a merged model
        model = load_base_model(folder, dtype, target)
    return model.eval(), load_processor(folder, config["image_size"])


class FtPolicy(Policy):
    name = "ft"
    privileged = False

    def __init__(self, path: str | Path, device: str = "auto", decoding: str = "score",
                 planner=None):
        if decoding not in DECODINGS:
            raise FtModelError(f"decoding {decoding!r}: choose one of {', '.join(DECODINGS)}")
        self.decoding = decoding
        self.path = str(Path(path).resolve())
        self.config = read_ft_config(self.path)
        self.actions = tuple(self.config["actions"])
        self.views = tuple(self.config["views"])
        # Runs trained before conditioning existed carry no key: the paper's P_min.
        self.condition_on = self.config.get("condition_on", "none")
        if self.condition_on != "none" and planner is None:
            raise FtModelError(f"--model-path {path} was trained with --condition-on "
                               f"{self.condition_on}: its P_min line comes from a planner; "
                               "name the planner's backend (--backend PROFILE)")
        self.planner_backend = planner if self.condition_on != "none" else None
        self.model, self.processor = _load(self.path, device)
        self.call_log = self.event_log = lambda record: None
        self.reset("", 0)

    def attach_logs(self, call_log, event_log) -> None:
        self.call_log, self.event_log = call_log, event_log

    def reset(self, task: str, seed: int) -> None:
        self._decisions = 0
        self._seconds = 0.0
        # A policy that always takes the most probable unit and sees no
        # history can loop forever between two states (MV_FWD, MV_BACK, ...);
        # drawing breaks such loops, reproducibly for an episode's seed.
        self._rng = np.random.default_rng(seed)
        self.conditioner = None
        if self.planner_backend is not None:
            from showharness_drake.train.conditioning import PlanConditioner, PlannerAgent
            agent = PlannerAgent(self.planner_backend, self.views,
                                 lambda r: self.call_log(r), lambda r: self.event_log(r))
            self.conditioner = PlanConditioner(self.condition_on, agent)

    def stats(self) -> dict:
        return {"decisions": self._decisions,
                "mean_decision_s": self._seconds / self._decisions if self._decisions else None}

    def decide(self, observation: Observation) -> Decision:
        missing = [v for v in self.views if v not in observation.images]
        if missing:
            raise PolicyError(f"the ft model was trained on views {list(self.views)}; "
                              f"this scenario lacks {missing}")
        recent = recent_moves([h.action.token for h in observation.history],
                              self.config["history_length"])
        images = [np.asarray(observation.images[v]) for v in self.views]
        for _ in range(MAX_STAGE_DONES):
            condition = self.conditioner.line(observation) if self.conditioner else ""
            unit, p = self._choose(observation, recent, images, condition)
            if not (self.conditioner and self.conditioner.completes_stage(unit, observation.step)):
                break
        # Moves go by the step the demonstrations moved by; the gripper and
        # rotation units ignore it.
        step = self.config.get("move_step") or "fine"
        return Decision((parse_action(unit),), step, f"ft: {unit} p={p:.3f}", info={"p": p})

    def _choose(self, observation: Observation, recent, images, condition: str):
        """(unit, its probability) for one P_min, logged."""
        from showharness_drake.train.scoring import greedy_trie, probabilities, score_units
        start = time.perf_counter()
        messages = minimal_messages(observation.task, recent, len(images), self.actions,
                                    condition=condition)
        prompt = self.processor.encode_prompt(messages, images)
        record = {"step": observation.step, "role": "controller", "policy": "ft",
                  "model": self.path, "decoding": self.decoding, "recent_moves": recent}
        if condition:
            record["condition"] = condition
        if self.decoding in ("score", "sample"):
            scores = score_units(self.model, self.processor, prompt, self.actions)
            probs = probabilities(scores)
            if self.decoding == "score":
                unit = max(probs, key=probs.get)
            else:
                units = list(probs)
                weights = np.array([probs[u] for u in units])
                unit = units[self._rng.choice(len(units), p=weights / weights.sum())]
            p = probs[unit]
            record.update(candidates=probs, log_likelihoods=scores)
        else:
            unit, token_probs = greedy_trie(self.model, self.processor, prompt, self.actions)
            p = float(np.prod(token_probs))
            record.update(token_probabilities=token_probs)
        seconds = time.perf_counter() - start
        self._decisions += 1
        self._seconds += seconds
        self.call_log(dict(record, chosen=unit, latency_s=seconds, frame_pixel_sha256={
            v: pixel_sha256(observation.images[v]) for v in self.views}))
        return unit, p


def make_ft_policy(model_path: str | None, decoding: str = "score", planner=None) -> FtPolicy:
    """The one place the ft policy is constructed (move onto the policy
    registry with it). `planner`: the VlmSettings whose backend makes the
    plan of a run trained with a condition (None: no planner)."""
    if not model_path:
        raise FtModelError("--policy ft needs --model-path RUN (the --out folder of `showharness train`)")
    config = read_ft_config(model_path)
    from showharness_drake.train import require_ft
    require_ft()
    backend = None
    if planner is not None and config.get("condition_on", "none") != "none":
        from showharness_drake.agent.vlm_settings import _backend   # the settings' one backend maker
        backend = _backend(planner)[0]
    return FtPolicy(model_path, decoding=decoding, planner=backend)
