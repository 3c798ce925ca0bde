"""Gymnasium environments over the Drake simulation, one id per task.

    import gymnasium
    import showharness_drake.gym_env            # registers showharness/<Task>-v0
    env = gymnasium.make("showharness/BlockToPlate-v0", render_mode="rgb_array")
    observation, info = env.reset(seed=0)     # the CLI's --seed 0 placement
    observation, reward, terminated, truncated, info = env.step(0)   # MV_FWD, fine

One `step` is one semantic unit, executed until it settles: the environment
drives an EpisodeSession whose policy is a QueuedPolicy, so the simulation
pauses each time the policy is asked for a unit and `step` submits the next
one. The action space is a Discrete index into `action_table()` (documented
in docs/library.md); observations are the camera images and a proprioceptive
vector; the reward is sparse: 1 on the step that ends the episode in
success, else 0. By the paper's protocol (protocol.py) that is the DONE
(of every arm, on a rig) after which the task's predicate holds, judged
once DONE's settle time has passed: `terminated` is True on DONE, the
predicate holding or not, and `truncated` at the step cap (a timeout, no
reward even where the predicate held). With `protocol="stop_on_success"`
the episode terminates, rewarded, on the first step the predicate holds.
`info["success"]` is the predicate now, whatever the protocol. On a two-arm rig (the two-arm tasks default to
agilex_dual_sim) the action space is a MultiDiscrete with one index per arm,
in the scenario's arm order, each table ending in STILL; each arm has its own
`proprio_<arm>` vector. Needs the `gym` extra (pip install "showharness-drake[gym]").
"""

from __future__ import annotations

import contextlib
import dataclasses
from pathlib import Path

import numpy as np

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError as e:
    raise ImportError("showharness_drake.gym_env needs Gymnasium: pip install "
                      "'showharness-drake[gym]'") from e

from showharness_drake.actions import MOVE_DIRECTIONS, ROTATION_UNITS, Unit, parse_action, single
from showharness_drake.records import END_DONE, END_SUCCESS
from showharness_drake.agent.policies.queued import QueuedJointPolicy, QueuedPolicy
from showharness_drake.agent.policy import Decision
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.episode import EpisodeSession
from showharness_drake.eval.suites import check_condition
from showharness_drake.paths import DEFAULT_SCENARIO_NAME, DEFAULT_TWO_ARM_SCENARIO_NAME
from showharness_drake.protocol import EpisodeProtocol
from showharness_drake.scenario import Scenario, load_scenario
from showharness_drake.station import ports
from showharness_drake.tasks.registry import TASKS, get_task
from showharness_drake.tasks.trial import prepare_trial
from showharness_drake.tasks.variations import task_under, trial_scenario

NAMESPACE = "showharness"
STEP_SIZES = ("fine", "coarse")
# The gripper units and DONE. STILL is left out: it holds an idle arm of a
# two-arm rig, a no-op on one arm.
END_UNITS = (Unit.GRASP, Unit.RELEASE, Unit.DONE)
# Proprioception, in this order: measured tool pose [x y z roll pitch yaw]
# (m, rad; motion frame), finger width (m), then the arm's joint positions (rad).
POSE_FIELDS = 6


@dataclasses.dataclass(frozen=True)
class ActionEntry:
    """One index of the Discrete action space."""

    token: str          # a unit as parse_action reads it
    step: str = "fine"  # the translation step of a move: fine | coarse

    @property
    def label(self) -> str:
        return f"{self.token}@{self.step}" if self.step != "fine" else self.token


def env_id(task: str) -> str:
    """block_to_plate -> showharness/BlockToPlate-v0"""
    return f"{NAMESPACE}/{''.join(part.capitalize() for part in task.split('_'))}-v0"


def action_table(embodiment: EmbodimentSpec, rotation: bool,
                 still: bool = False) -> tuple[ActionEntry, ...]:
    """Index -> unit. The first 15 are the same for every embodiment and task
    (moves at the fine then the coarse step, GRASP, RELEASE, DONE); where
    `rotation` is on, ROTATE_CW / ROTATE_CCW about each axis the embodiment
    turns about follow (as offered to a VLM), then the composite diagonals at
    both steps where the embodiment grounds them; with `still` (an arm of a
    two-arm rig) STILL is last."""
    moves = list(MOVE_DIRECTIONS)
    table = [ActionEntry(m.value, s) for s in STEP_SIZES for m in moves]
    table += [ActionEntry(u.value) for u in END_UNITS]
    if rotation:
        table += [ActionEntry(single(u, axis).token) for axis in embodiment.rotation_axes
                  for u in ROTATION_UNITS]
    if embodiment.composite_moves:
        pairs = [f"{a.value}+{b.value}" for i, a in enumerate(moves) for b in moves[i + 1:]
                 if not np.dot(MOVE_DIRECTIONS[a], MOVE_DIRECTIONS[b])]
        table += [ActionEntry(p, s) for s in STEP_SIZES for p in pairs]
    if still:
        table.append(ActionEntry(Unit.STILL.value))
    return tuple(table)


class ShowHarnessEnv(gym.Env):
    """One task of the suite as a Gymnasium environment.

    task       a task name (tasks/registry.py), also fixed by the registered id
    scenario   a packaged scenario name, a YAML path or a Scenario
    condition  an environment variation or diagonal_moves (tasks/variations.py)
    rotation   offer ROTATE_CW / ROTATE_CCW; None: where the task needs them
    record_dir record every episode there (episode folders, as the CLI writes)
    protocol   until_done (the paper's, default) or stop_on_success (protocol.py)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, task: str = "block_to_plate", scenario: str | Path | Scenario | None = None,
                 condition: str = "default", render_mode: str | None = None,
                 rotation: bool | None = None, record_dir: str | Path | None = None,
                 protocol: EpisodeProtocol | str = EpisodeProtocol.UNTIL_DONE):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}: choose one of "
                             f"{self.metadata['render_modes']} or None")
        check_condition(condition, get_task(task).name)
        self.task = task_under(get_task(task), condition)
        self.protocol = EpisodeProtocol(protocol)
        if scenario is None:
            scenario = (DEFAULT_TWO_ARM_SCENARIO_NAME if self.task.arms is not None
                        else DEFAULT_SCENARIO_NAME)
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.condition, self.render_mode = condition, render_mode
        self.record_dir = Path(record_dir) if record_dir is not None else None
        # The spaces come before any seed: from what every trial of this condition shares.
        played = trial_scenario(self.scenario, self.task, condition)
        self.arms = played.arms
        self.joint = len(self.arms) > 1
        rotation = self.task.needs_rotation if rotation is None else rotation
        self.tables = {a.name: action_table(a.embodiment, rotation, still=self.joint)
                       for a in self.arms}
        self.max_steps = self.task.step_cap(played.decision.max_steps)
        views = {c.name: spaces.Box(0, 255, (c.height, c.width, 3), np.uint8)
                 for c in played.cameras}
        proprio = lambda arm: spaces.Box(-np.inf, np.inf, (POSE_FIELDS + 1 + len(arm.arm_joints),),
                                         np.float32)
        if self.joint:
            self.action_space = spaces.MultiDiscrete([len(self.tables[a.name]) for a in self.arms])
            self.observation_space = spaces.Dict(
                {**views, **{f"proprio_{a.name}": proprio(a) for a in self.arms}})
        else:
            self.arm = self.arms[0]
            self.actions = self.tables[self.arm.name]
            self.action_space = spaces.Discrete(len(self.actions))
            self.observation_space = spaces.Dict({**views, "proprio": proprio(self.arm)})
        self._stack: contextlib.ExitStack | None = None
        self._session: EpisodeSession | None = None
        self._policy: QueuedPolicy | QueuedJointPolicy | None = None
        self._images: dict[str, np.ndarray] = {}
        self._episodes = 0

    # -- Gymnasium API --------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._close_session()
        # A given seed is the CLI's --seed: the same placement and variation.
        episode_seed = seed if seed is not None else int(self.np_random.integers(2**31 - 1))
        out_dir = None
        if self.record_dir is not None:
            out_dir = self.record_dir / f"episode{self._episodes:04d}_seed{episode_seed}"
        self._episodes += 1
        self._policy = (QueuedJointPolicy(tuple(a.name for a in self.arms), "gym") if self.joint
                        else QueuedPolicy("gym"))
        self._stack = contextlib.ExitStack()
        self._session = self._stack.enter_context(EpisodeSession(
            prepare_trial(self.scenario, self.task, self.condition, episode_seed),
            self._policy, out_dir, protocol=self.protocol))
        if self._session.advance():
            outcome = self._session.outcome()
            self._close_session()
            raise RuntimeError(f"the episode ended before its first unit: {outcome}")
        observation = self._observation()
        return observation, {"seed": episode_seed, **self._privileged()}

    def step(self, action):
        if self._session is None:
            raise gym.error.ResetNeeded("call reset() before step(), and again after an episode ends")
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        if self.joint:
            entries = {a.name: self.tables[a.name][int(i)] for a, i in zip(self.arms, action)}
            self._policy.submit({arm: Decision((parse_action(e.token),), e.step)
                                 for arm, e in entries.items()})
        else:
            entries = {self.arm.name: self.actions[int(action)]}
            self._policy.submit(Decision((parse_action(entries[self.arm.name].token),),
                                         entries[self.arm.name].step))
        ended = self._session.advance()
        outcomes = {}
        for arm, entry in entries.items():
            executed = self._session.history(arm)[-1]
            result = executed.result
            outcomes[arm] = {"step": executed.step, "unit": entry.label,
                             "status": result.status if result else "unsettled",
                             "reason": result.reason if result else
                             "the unit did not settle in its time budget"}
        info = ({"arms": outcomes} if self.joint else outcomes[self.arm.name]) | self._privileged()
        observation = self._observation()
        outcome = self._session.outcome()
        terminated = outcome is not None and outcome.reason in (END_SUCCESS, END_DONE)
        reward = 1.0 if outcome is not None and outcome.reason == END_SUCCESS else 0.0
        if ended:
            info["end"] = self._session.finish().reason
            self._close_session()
        return observation, reward, terminated, ended and not terminated, info

    def render(self):
        if self.render_mode != "rgb_array" or not self._images:
            return None
        # The views side by side, as in the episode video.
        height = max(image.shape[0] for image in self._images.values())
        return np.concatenate([np.pad(image, ((0, height - image.shape[0]), (0, 0), (0, 0)))
                               for image in self._images.values()], axis=1)

    def close(self):
        self._close_session()
        super().close()

    # -- helpers --------------------------------------------------------------------------
    def _close_session(self) -> None:
        """Close the session; one left mid-episode marks its folder interrupted."""
        if self._stack is not None:
            self._stack.close()
        self._stack = self._session = self._policy = None

    def _observation(self) -> dict[str, np.ndarray]:
        session = self._session
        asked = (next(iter(self._policy.last_observations.values()), None) if self.joint
                 else self._policy.last_observation)
        if session.outcome() is None and asked is not None:
            # Paused at a decision: the frames the policy was just asked with.
            self._images = dict(asked.images)
        else:
            self._images = session.frames()
        station = session.harness.station
        context = station.diagram.GetMyContextFromRoot(session.context)

        def proprio(arm) -> np.ndarray:
            port = lambda signal: station.diagram.GetOutputPort(ports.arm_port(arm.name, signal))
            X = port("ee_pose_measured").Eval(context)
            joints = port("joint_state_measured").Eval(context)[:len(arm.arm_joints)]
            return np.concatenate([X.translation(), X.rotation().ToRollPitchYaw().vector(),
                                   port("gripper_width_measured").Eval(context)[:1],
                                   joints]).astype(np.float32)

        states = ({f"proprio_{a.name}": proprio(a) for a in self.arms} if self.joint
                  else {"proprio": proprio(self.arm)})
        return {**{name: image.copy() for name, image in self._images.items()}, **states}

    def _privileged(self) -> dict:
        """Simulator ground truth for `info`: whether the task's success
        predicate holds now and where the task's bodies are (world xyz)."""
        harness, context = self._session.harness, self._session.context
        monitor_context = harness.monitor.GetMyContextFromRoot(context)
        success = bool(harness.monitor.GetOutputPort("task_success").Eval(monitor_context)[0] > 0.5)
        world = harness.monitor.world_state(monitor_context)
        return {"success": success,
                "bodies": {name: X.translation().tolist() for name, X in world.poses.items()}}


def _register() -> None:
    for name in TASKS:
        gym.register(id=env_id(name), entry_point=f"{__name__}:ShowHarnessEnv",
                     kwargs={"task": name})


_register()
