"""DecisionSystem: the one place a policy is called.

Every `check_period` it asks: has the last unit of every arm settled (tool
within the position/rotation tolerance of the setpoint and nearly still, or
for gripper units the fingers stopped), or has its time budget run out? If so
it closes each arm's step record, checks whether the episode is over (by
the episode protocol, protocol.py: DONE of every arm, judged after DONE's
settle time, or the step cap; or, stopping on success, the first time the
task's success check holds), and otherwise takes the next units: from the current
open-loop chunks if any are queued, else from a fresh decision: one arm asks
`policy.decide(observation)`; a two-arm rig asks a joint policy
`policy.decide_joint({arm: observation})`, one unit per arm (STILL for an idle
one), and waits until both have settled. A continuous target (targets.py,
a learned low-level policy's) is not waited on: its step closes when its
control period is over, so the policy is asked at its rate. Camera frames are read right then,
before the units execute, so each recorded frame pairs with the units chosen
from it. In simulation the policy's thinking costs no simulated time: the
arms hold their setpoints while it thinks.

Episode bookkeeping lives in the Context (abstract state); the step records,
outcomes and listener hooks are records.py's types; file output is a
listener's business (data/recorder.py), called from here.
"""

from __future__ import annotations

import dataclasses
import time
import traceback

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from showharness_drake.actions import Action, Unit, single
from showharness_drake.agent.execution import judge_motion, pose_from_vector
from showharness_drake.agent.policy import (
    AwaitingInput, Decision, HistoryEntry, Observation, Policy, Proprioception, is_joint_policy)
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.interpreter import ActionCommand
from showharness_drake.protocol import EpisodeProtocol
from showharness_drake.records import (
    END_DONE, END_POLICY_ERROR, END_STEP_CAP, END_SUCCESS, EpisodeListener, EpisodeOutcome,
    StepRecord)
from showharness_drake.scenario import DecisionConfig
from showharness_drake.station import ports
from showharness_drake.targets import is_target

PAUSED = "awaiting input"


@dataclasses.dataclass(frozen=True)
class _ArmState:
    seq: int = 0                        # last issued command
    command: ActionCommand = ActionCommand()
    in_flight: StepRecord | None = None
    queue: tuple[Action, ...] = ()
    queue_step: float = 0.0
    history: tuple[HistoryEntry, ...] = ()
    finished: bool = False              # said DONE; holds still from then on


@dataclasses.dataclass(frozen=True)
class _State:
    arms: tuple[_ArmState, ...] = ()    # in the order of DecisionSystem.arms
    steps: int = 0                      # decisions taken (one unit per arm each)
    issued_time: float = 0.0
    outcome: EpisodeOutcome | None = None
    awaiting: bool = False              # paused: the policy had no decision yet

    def __deepcopy__(self, memo):
        # Immutable: Drake clones abstract state at every unrestricted
        # update, and sharing is safe where nothing is ever mutated.
        return self


@dataclasses.dataclass(frozen=True)
class ArmBinding:
    """What the DecisionSystem needs to know of one arm."""

    name: str
    embodiment: EmbodimentSpec
    num_joints: int


def pose_vector(X: RigidTransform) -> tuple:
    from pydrake.math import RollPitchYaw
    rpy = RollPitchYaw(X.rotation()).vector()
    return tuple(float(v) for v in np.concatenate([X.translation(), rpy]))


def image_to_rgb(image: ImageRgba8U) -> np.ndarray:
    return np.array(image.data[:, :, :3], copy=True)


STILL = single(Unit.STILL)


class DecisionSystem(LeafSystem):
    """Inputs, per arm: its measured signals and interpreter outputs
    (``<arm>.ee_pose_measured``, ``<arm>.step_result``, ...); one image port
    per camera; ``task_success`` (1 when the task's success predicate holds)
    and, for a privileged policy only, ``body_poses``.
    Output, per arm: ``<arm>.action`` (ActionCommand) for its SemanticInterpreter."""

    def __init__(self, policy: Policy, arms: list[ArmBinding], config: DecisionConfig,
                 cameras: list[str], task_text: str,
                 privileged_bodies: dict[str, int] | None = None,
                 listener: EpisodeListener | None = None,
                 protocol: EpisodeProtocol = EpisodeProtocol.UNTIL_DONE):
        super().__init__()
        self._policy = policy
        self.protocol = EpisodeProtocol(protocol)
        self.arms = list(arms)
        self._joint = is_joint_policy(policy)
        if len(self.arms) > 1 and not self._joint:
            raise ValueError(f"policy {policy.name!r} drives one arm; this rig has "
                             f"{[a.name for a in self.arms]}: give it a joint policy")
        if len(self.arms) == 1 and self._joint and tuple(policy.arms) != (self.arms[0].name,):
            raise ValueError(f"joint policy {policy.name!r} drives {policy.arms}, "
                             f"the rig has {[a.name for a in self.arms]}")
        self._cfg = config
        self._task = task_text
        self._listener = listener or EpisodeListener()
        if policy.privileged and privileged_bodies is None:
            raise ValueError(f"policy {policy.name!r} needs privileged state; pass privileged_bodies")
        self._bodies = privileged_bodies if policy.privileged else None

        self._ports = []
        for arm in self.arms:
            p = lambda s, arm=arm.name: ports.arm_port(arm, s)
            self._ports.append(dict(
                step_result=self.DeclareAbstractInputPort(p("step_result"), AbstractValue.Make(None)),
                setpoint=self.DeclareAbstractInputPort(
                    p("ee_pose_command"), AbstractValue.Make(RigidTransform())),
                measured=self.DeclareAbstractInputPort(
                    p("ee_pose_measured"), AbstractValue.Make(RigidTransform())),
                joints=self.DeclareVectorInputPort(p("joint_state_measured"), 2 * arm.num_joints),
                width=self.DeclareVectorInputPort(p("gripper_width_measured"), 1),
                wrench=self.DeclareVectorInputPort(p("wrench_estimated"), 6)))
        self._images = {
            c: self.DeclareAbstractInputPort(ports.camera_port(c), AbstractValue.Make(ImageRgba8U()))
            for c in cameras}
        self._depth = {
            c: self.DeclareAbstractInputPort(ports.camera_port(c, "depth_image"),
                                             AbstractValue.Make(ImageDepth32F()))
            for c in getattr(policy, "depth_views", ())}
        self._success = self.DeclareVectorInputPort("task_success", 1)
        self._body_poses = (self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()])) if self._bodies else None)

        initial = _State(arms=tuple(_ArmState() for _ in self.arms))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(initial))
        # Per arm, tool position and finger width at the previous check: speed estimates.
        self._previous = self.DeclareDiscreteState(4 * len(self.arms))
        ticket = {self.abstract_state_ticket(self._state_index)}
        for index, arm in enumerate(self.arms):
            self.DeclareAbstractOutputPort(
                ports.arm_port(arm.name, "action"), lambda: AbstractValue.Make(ActionCommand()),
                lambda context, output, index=index: output.set_value(
                    self._get(context).arms[index].command),
                prerequisites_of_calc=ticket)
        self.DeclareInitializationDiscreteUpdateEvent(self._remember)
        self.DeclarePeriodicDiscreteUpdateEvent(config.check_period, 0.0, self._remember)
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.check_period, 0.0, self._tick)

    # -- public helpers for the runner -------------------------------------------------
    def _get(self, context) -> _State:
        return context.get_abstract_state(self._state_index).get_value()

    def outcome(self, context) -> EpisodeOutcome | None:
        return self._get(context).outcome

    def history(self, context, arm: str | None = None) -> tuple[HistoryEntry, ...]:
        """The executed units of `arm` (of the only arm when None)."""
        return self._get(context).arms[self._arm_index(arm)].history

    def steps(self, context) -> int:
        return self._get(context).steps

    def in_flight(self, context) -> list[StepRecord]:
        """The units issued and not yet settled (a run cut short writes them down)."""
        return [arm.in_flight for arm in self._get(context).arms if arm.in_flight is not None]

    def _arm_index(self, arm: str | None) -> int:
        if arm is None:
            if len(self.arms) != 1:
                raise ValueError("name the arm: this rig has " + ", ".join(a.name for a in self.arms))
            return 0
        return [a.name for a in self.arms].index(arm)

    # -- events ------------------------------------------------------------------------
    def _remember(self, context, discrete_state):
        values = []
        for p in self._ports:
            values += [*p["measured"].Eval(context).translation(), p["width"].Eval(context)[0]]
        discrete_state.set_value(self._previous, np.array(values))
        return EventStatus.Succeeded()

    def _arm_settled(self, context, index: int, arm: _ArmState, elapsed: float) -> tuple[bool, bool]:
        """(settled, timed_out) for the unit in flight on one arm."""
        p = self._ports[index]
        action = arm.command.action
        gripper = action is not None and action.is_gripper
        budget = self._cfg.gripper_time_budget if gripper else self._cfg.move_time_budget
        if arm.seq > 0:
            result = p["step_result"].Eval(context)
            if result is None or result.seq != arm.seq:
                return (False, False) if elapsed < budget else (True, True)
            if result.blocked:
                # It moved nothing: the arm may still be on its way to the
                # setpoint of a unit it did not reach, which is no wait of this one.
                return True, False
        previous = context.get_discrete_state(self._previous).get_value()[4 * index:4 * index + 4]
        X = p["measured"].Eval(context)
        width = p["width"].Eval(context)[0]
        dt = self._cfg.check_period
        if action is not None and action.unit is Unit.DONE:
            return elapsed >= self._cfg.done_settle_time, False
        if is_target(action):
            return elapsed >= action.period - 1e-9, False
        if gripper:
            still = abs(width - previous[3]) / dt < self._cfg.gripper_speed_tolerance
            ok = still and elapsed >= self._cfg.gripper_min_time
        else:
            X_d = p["setpoint"].Eval(context)
            pos_err = np.linalg.norm(X_d.translation() - X.translation())
            rot_err = np.degrees(X_d.rotation().InvertAndCompose(X.rotation()).ToAngleAxis().angle())
            speed = np.linalg.norm(X.translation() - previous[:3]) / dt
            ok = (pos_err < self._cfg.position_tolerance
                  and rot_err < self._cfg.rotation_tolerance_deg
                  and speed < self._cfg.speed_tolerance)
        if ok:
            return True, False
        return (True, True) if elapsed >= budget else (False, False)

    def _tick(self, context, state_out):
        state = self._get(context)
        if state.outcome is not None:
            return EventStatus.DidNothing()
        t = context.get_time()
        timed_out = [False] * len(self.arms)
        if not state.awaiting:
            elapsed = t - state.issued_time
            for i, arm in enumerate(state.arms):
                settled, timed_out[i] = self._arm_settled(context, i, arm, elapsed)
                if not settled:
                    return EventStatus.DidNothing()
        arms = [self._close_step(context, i, arm, t - state.issued_time, timed_out[i])
                for i, arm in enumerate(state.arms)]
        set_state = lambda new: state_out.get_mutable_abstract_state(self._state_index).set_value(new)

        outcome = self._check_end(context, state.steps, arms, t)
        if outcome is not None:
            self._listener.on_episode_end(outcome, self._read_frames(context))
            set_state(dataclasses.replace(state, arms=tuple(arms), outcome=outcome))
            return self._over(outcome)

        frames = self._read_frames(context)
        decisions: dict[int, Decision] = {}
        wall = 0.0
        if all(arm.finished or not arm.queue for arm in arms):
            observations = {a.name: self._observe(context, i, frames, arms[i], state.steps)
                            for i, a in enumerate(self.arms) if not arms[i].finished}
            start = time.perf_counter()
            try:
                decisions = self._ask(observations)
            except AwaitingInput:
                # Keep the closed steps, ask again at the next tick.
                set_state(dataclasses.replace(state, arms=tuple(arms), awaiting=True))
                return EventStatus.ReachedTermination(self, PAUSED)
            except Exception as e:  # the episode ends cleanly and says why
                where = traceback.extract_tb(e.__traceback__)[-1]
                outcome = EpisodeOutcome(
                    END_POLICY_ERROR, False, state.steps, t,
                    f"{type(e).__name__}: {e} (at {where.filename}:{where.lineno})")
                self._listener.on_episode_end(outcome, frames)
                set_state(dataclasses.replace(
                    state, arms=tuple(dataclasses.replace(a, queue=()) for a in arms),
                    outcome=outcome, awaiting=False))
                return self._over(outcome)
            wall = time.perf_counter() - start

        new_arms = []
        for i, (binding, arm) in enumerate(zip(self.arms, arms)):
            decision = decisions.get(i)
            if decision is not None:
                queue, step = decision.actions, binding.embodiment.step_for(decision.step)
                source, reasoning, info = "policy", decision.reasoning, decision.info
            else:
                queue, step = arm.queue, arm.queue_step
                source, reasoning, info = ("chunk" if queue else "idle"), "", {}
                if not queue:
                    queue = (STILL,)
            action, queue = queue[0], queue[1:]
            step_value = (binding.embodiment.rotation_step_deg if action.is_rotation
                          else 0.0 if is_target(action) else step)
            p = self._ports[i]
            record = StepRecord(
                step=state.steps, token=action.token, kind=action.kind, step_size=step_value,
                source=source, time=t, ee_pose=pose_vector(p["measured"].Eval(context)),
                gripper_width=float(p["width"].Eval(context)[0]),
                decision_wall_time=wall if decision is not None else 0.0,
                reasoning=reasoning, info=dict(info) if isinstance(info, dict) else {},
                arm=binding.name,
                joint_positions=tuple(float(q) for q in
                                      p["joints"].Eval(context)[:binding.num_joints]))
            self._listener.on_decision(record, frames)
            seq = arm.seq + 1
            new_arms.append(dataclasses.replace(
                arm, seq=seq, command=ActionCommand(seq, action, step_value), in_flight=record,
                queue=queue, queue_step=step))
        set_state(_State(arms=tuple(new_arms), steps=state.steps + 1, issued_time=t))
        return EventStatus.Succeeded()

    def _ask(self, observations: dict[str, Observation]) -> dict[int, Decision]:
        """The policy's decisions, by arm index (arms it left out hold still)."""
        names = [a.name for a in self.arms]
        if self._joint:
            answer = self._policy.decide_joint(observations)
            unknown = sorted(set(answer) - set(observations))
            if unknown:
                raise ValueError(f"joint policy answered for arms {unknown} it was not asked for")
        else:
            (arm, observation), = observations.items()
            answer = {arm: self._policy.decide(observation)}
        for arm, decision in answer.items():   # a bad step ends it like a bad answer
            self.arms[names.index(arm)].embodiment.step_for(decision.step)
        return {names.index(arm): decision for arm, decision in answer.items()}

    def _close_step(self, context, index: int, arm: _ArmState, elapsed: float,
                    timed_out: bool) -> _ArmState:
        """Log the settled unit of one arm and add it to its history."""
        if arm.in_flight is None:
            return arm
        p = self._ports[index]
        result = p["step_result"].Eval(context)
        if result is not None and result.seq != arm.seq:
            result = None  # timed out before the interpreter took the unit
        action = arm.command.action
        X_after, X_target = p["measured"].Eval(context), p["setpoint"].Eval(context)
        # The row says what the tool did: not_reached where it did not follow.
        result = judge_motion(self.arms[index].embodiment, action, result,
                              pose_from_vector(arm.in_flight.ee_pose), X_after, X_target,
                              self._cfg, elapsed)
        done = dataclasses.replace(
            arm.in_flight, result=result, settle_time=elapsed,
            timed_out=timed_out, ee_pose_after=pose_vector(X_after),
            gripper_width_after=float(p["width"].Eval(context)[0]),
            ee_target=pose_vector(X_target))
        self._listener.on_step_end(done)
        moved = tuple(float(a - b) for a, b in zip(done.ee_pose_after[:3], done.ee_pose[:3]))
        return dataclasses.replace(
            arm, in_flight=None, finished=arm.finished or action.unit is Unit.DONE,
            history=arm.history + (HistoryEntry(done.step, action, done.result, moved),))

    def _over(self, outcome: EpisodeOutcome) -> EventStatus:
        # The Simulator applies this update and returns from AdvanceTo: no
        # per-step monitor needed to notice the end.
        return EventStatus.ReachedTermination(self, f"episode over: {outcome.reason}")

    def _check_end(self, context, steps: int, arms: list[_ArmState], t: float) -> EpisodeOutcome | None:
        success = bool(self._success.Eval(context)[0] > 0.5)
        done = all(arm.finished for arm in arms)
        if self.protocol is EpisodeProtocol.STOP_ON_SUCCESS:
            if success:
                return EpisodeOutcome(END_SUCCESS, True, steps, t)
            if done:
                return EpisodeOutcome(END_DONE, False, steps, t,
                                      "the policy said DONE before the task's success check held")
        elif done:
            # The last DONE has settled (done_settle_time): the scene is judged as it rests.
            if success:
                return EpisodeOutcome(END_SUCCESS, True, steps, t)
            return EpisodeOutcome(END_DONE, False, steps, t,
                                  "the policy said DONE; the task's success check did not hold "
                                  "after the settle time")
        if steps >= self._cfg.max_steps:
            held = ("; the task's success check held, but the policy never said DONE"
                    if success else "")
            return EpisodeOutcome(END_STEP_CAP, False, steps, t,
                                  f"reached the {self._cfg.max_steps}-step cap{held}")
        return None

    def _read_frames(self, context) -> dict[str, np.ndarray]:
        return {name: image_to_rgb(port.Eval(context)) for name, port in self._images.items()}

    def _observe(self, context, index: int, frames, arm: _ArmState, steps: int) -> Observation:
        p, binding = self._ports[index], self.arms[index]
        closed = False
        for entry in reversed(arm.history):
            if entry.action.is_gripper:
                closed = entry.action.unit is Unit.GRASP
                break
        proprio = Proprioception(
            ee_pose=p["measured"].Eval(context), ee_setpoint=p["setpoint"].Eval(context),
            gripper_width=float(p["width"].Eval(context)[0]), gripper_closed=closed,
            joint_positions=np.array(p["joints"].Eval(context)[:binding.num_joints]),
            wrench=np.array(p["wrench"].Eval(context)))
        privileged = None
        if self._bodies is not None:
            poses = self._body_poses.Eval(context)
            privileged = {name: poses[i] for name, i in self._bodies.items()}
        depth = {name: np.array(port.Eval(context).data[:, :, 0], copy=True)
                 for name, port in self._depth.items()}
        return Observation(step=steps, time=context.get_time(), task=self._task,
                           images=frames, proprio=proprio, history=arm.history,
                           privileged=privileged, arm=binding.name, depth=depth)
