"""One episode: the harness diagram around a station, run until it ends.

    DecisionSystem --action--> SemanticInterpreter --ee_pose_command / gripper_command--> station
          ^                                                                                  |
          +------ images, proprioception, step results, task success <--------------------+

This is the place that knows both the station builder and the agent, which
keeps agent/ free of station imports (and lets a hardware station slot in).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from showharness_drake import interrupts
from showharness_drake.agent.decision import ArmBinding, DecisionSystem
from showharness_drake.agent.policy import Policy
from showharness_drake.data.recorder import EpisodeRecorder
from showharness_drake.dense_sampler import add_dense_sampler
from showharness_drake.durable import RecordingError
from showharness_drake.episode_listeners import CollisionCounter, ProgressOnly, TimedListener
from showharness_drake.interpreter import SemanticInterpreter
from showharness_drake.protocol import EpisodeProtocol
from showharness_drake.records import END_POLICY_ERROR, EpisodeListener, EpisodeOutcome
from showharness_drake.scenario import Scenario, controller_name
from showharness_drake.station import ports
from showharness_drake.station.safety_projection import arm_unit_motion
from showharness_drake.station.sim_station import SimStation, build_sim_station, with_depth
from showharness_drake.tasks.collisions import ArmCollisionMonitor
from showharness_drake.tasks.monitor import TaskSuccessMonitor
from showharness_drake.tasks.task_types import TaskSpec
from showharness_drake.tasks.trial import Trial


# The episode ended because the policy's model server failed (5xx, timeouts,
# refused connections, oversized answers...), not by any decision of the policy.
END_INFRASTRUCTURE = "infrastructure_error"


@dataclasses.dataclass
class Harness:
    diagram: object
    station: SimStation
    interpreters: dict[str, SemanticInterpreter]    # one per arm
    decision: DecisionSystem
    monitor: TaskSuccessMonitor
    collisions: ArmCollisionMonitor | None = None   # rigs with more than one arm


def build_harness(scenario: Scenario, task: TaskSpec, policy: Policy,
                  listener: EpisodeListener | None = None, meshcat=None,
                  protocol: EpisodeProtocol = EpisodeProtocol.UNTIL_DONE,
                  record_rate: float | None = None) -> Harness:
    """`record_rate` (Hz) adds the dense record's sampler, feeding `listener.on_sample`."""
    if task.arms is not None and sorted(task.arms) != sorted(scenario.arm_names):
        raise ValueError(f"task {task.name!r} is written for arms {list(task.arms)}; "
                         f"the scenario has {scenario.arm_names}")
    # Depth is rendered only for the views the policy reads it from.
    station = build_sim_station(with_depth(scenario, getattr(policy, "depth_views", ())),
                                meshcat=meshcat)
    bodies = station.body_indices()
    missing = [b for b in task.bodies if b not in bodies]
    if missing:
        raise ValueError(f"task {task.name!r} needs bodies {missing} that the scenario lacks")
    decision_config = dataclasses.replace(
        scenario.decision, max_steps=step_cap(task, scenario, policy),
        done_settle_time=task.settle_time(scenario.decision.done_settle_time))

    builder = DiagramBuilder()
    st = builder.AddNamedSystem("station", station.diagram)
    decision = builder.AddNamedSystem("decision", DecisionSystem(
        policy, [ArmBinding(a.name, a.embodiment, len(a.arm_joints)) for a in scenario.arms],
        decision_config, station.camera_names, task.instruction,
        privileged_bodies=bodies if policy.privileged else None, listener=listener,
        protocol=protocol))
    monitor = builder.AddNamedSystem("task_monitor", TaskSuccessMonitor(
        task, {a.name: a.embodiment.gripper_open_width for a in scenario.arms}, bodies))
    interpreters = {}
    for arm in scenario.arms:
        # The interpreter polls for new commands at the decision rate, one plant
        # step after the DecisionSystem, so a unit starts at most one step late
        # and every event lands on a plant step.
        interpreter = interpreters[arm.name] = builder.AddNamedSystem(
            f"{arm.name}.interpreter", SemanticInterpreter(
                arm.embodiment, arm.name, update_period=decision_config.check_period,
                update_offset=scenario.plant_config.time_step or 0.001,
                reach_check=_reach_check(scenario, arm) if arm.embodiment.check_reach else None,
                num_joints=len(arm.arm_joints)))
        wire_arm(builder, arm.name, st, interpreter, decision, monitor)
    for camera in station.camera_names:
        builder.Connect(st.GetOutputPort(ports.camera_port(camera)),
                        decision.GetInputPort(ports.camera_port(camera)))
    for camera in getattr(policy, "depth_views", ()):
        depth = ports.camera_port(camera, "depth_image")
        builder.Connect(st.GetOutputPort(depth), decision.GetInputPort(depth))
    builder.Connect(st.GetOutputPort("body_poses"), monitor.GetInputPort("body_poses"))
    builder.Connect(st.GetOutputPort("body_spatial_velocities"),
                    monitor.GetInputPort("body_spatial_velocities"))
    builder.Connect(monitor.GetOutputPort("task_success"), decision.GetInputPort("task_success"))
    if policy.privileged:
        builder.Connect(st.GetOutputPort("body_poses"), decision.GetInputPort("body_poses"))
    if record_rate:
        add_dense_sampler(builder, st, {a.name: len(a.arm_joints) for a in scenario.arms},
                          station.camera_names, record_rate, (listener or EpisodeListener()).on_sample)
    collisions = None
    if len(scenario.arms) > 1:
        collisions = builder.AddNamedSystem("arm_collisions", _collision_monitor(station, decision_config))
        builder.Connect(st.GetOutputPort("contact_results"), collisions.GetInputPort("contact_results"))
        builder.Connect(st.GetOutputPort("query_object"), collisions.GetInputPort("query_object"))
    diagram = builder.Build()
    diagram.set_name("showharness")
    return Harness(diagram, station, interpreters, decision, monitor, collisions)


def _collision_monitor(station: SimStation, config) -> ArmCollisionMonitor:
    plant = station.plant
    arm_bodies, finger_bodies = {}, {}
    for name, handles in station.arms.items():
        arm_bodies[name] = {int(b) for b in plant.GetBodyIndices(handles.instance)}
        finger_bodies[name] = {int(plant.GetJointByName(j, handles.instance).child_body().index())
                               for j in handles.config.finger_joints}
    return ArmCollisionMonitor(plant, arm_bodies, finger_bodies, period=config.check_period)


def _reach_check(scenario: Scenario, arm):
    """The arm's reach check (the one the hardware harness and the Piper
    driver plan with too) as the interpreter asks it: "" or why not."""
    return arm_unit_motion(scenario, arm).reach_check()


def step_cap(task: TaskSpec, scenario: Scenario, policy: Policy) -> int:
    """Decisions an episode may take: the task's cap of units, or the cap of
    control steps of a policy that commands continuous targets at a rate."""
    return getattr(policy, "control_step_cap", None) or task.step_cap(scenario.decision.max_steps)


def wire_arm(builder, arm: str, station, interpreter, decision, monitor=None) -> None:
    """One arm's connections, by the port contract's names: the interpreter
    drives the station's inputs; the station's measured outputs feed every
    system that declares an input of that name (a hardware harness has no
    task monitor)."""
    p = lambda signal: ports.arm_port(arm, signal)
    builder.Connect(decision.GetOutputPort(p("action")), interpreter.GetInputPort("action"))
    for signal in ports.ARM_INPUTS:
        builder.Connect(interpreter.GetOutputPort(p(signal)), station.GetInputPort(p(signal)))
    for signal in ("ee_pose_command", "step_result"):
        builder.Connect(interpreter.GetOutputPort(p(signal)), decision.GetInputPort(p(signal)))
    for signal in ports.ARM_OUTPUTS:
        for system in (interpreter, decision, monitor):
            if system is not None and system.HasInputPort(p(signal)):
                builder.Connect(station.GetOutputPort(p(signal)), system.GetInputPort(p(signal)))


@dataclasses.dataclass
class EpisodeResult:
    success: bool
    reason: str
    steps: int
    sim_time: float
    wall_time: float
    detail: str = ""
    shortest_steps: int | None = None
    policy_stats: dict | None = None
    final_state: dict | None = None    # ground truth at the end: poses and speeds
    out_dir: str | None = None
    renderer: str | None = None        # the engine that drew the cameras: vtk | gl
    # Wall seconds of the parts of wall_time: "build" (diagram, context, Simulator
    # initialization), "first_frame" (the renderer's start-up, paid before the
    # loop), "loop" (AdvanceTo) and "recording" (the listener's share of the loop).
    timing: dict | None = None
    collisions: int | None = None      # arm-arm collisions (rigs with several arms)
    protocol: str = EpisodeProtocol.UNTIL_DONE.value   # how it ended and was judged (protocol.py)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def run_episode(trial: Trial, policy: Policy, out_dir: Path | None = None,
                scenario_path: str = "", meshcat=None, progress=None,
                protocol: EpisodeProtocol = EpisodeProtocol.UNTIL_DONE,
                record_rate: float | None = None) -> EpisodeResult:
    """Run one episode of a prepared trial (tasks/trial.py) under the episode
    `protocol` (protocol.py); with `out_dir`, record it there.
    `progress(record)` is called after every executed unit; `record_rate`
    (Hz) adds the dense record (data/dense.py) to the folder."""
    session = EpisodeSession(trial, policy, out_dir, scenario_path=scenario_path,
                             meshcat=meshcat, progress=progress, protocol=protocol,
                             record_rate=record_rate)
    with session:
        if not session.advance():
            raise RuntimeError(f"policy {policy.name!r} paused the episode (AwaitingInput): "
                               "drive it through an EpisodeSession instead of run_episode")
        return session.finish()


class EpisodeSession:
    """One episode that is advanced in pieces, for callers that feed the
    policy from outside (GUMI, the Gymnasium environment) or watch it live.

        with EpisodeSession(trial, policy, out_dir) as session:   # trial: tasks/trial.py
            while not session.advance():   # False: the policy raised AwaitingInput
                ...                        # give the policy its next decision
            result = session.finish()

    `advance(until)` runs the simulation until the episode ends, the policy
    pauses, or simulated time `until`; `frames()` renders every camera now.
    Leaving the `with` block without `finish()` (an exception, Ctrl-C) closes
    the episode folder marked `interrupted`, every executed step kept."""

    def __init__(self, trial: Trial, policy: Policy, out_dir: Path | None = None,
                 scenario_path: str = "", meshcat=None, progress=None,
                 realtime_rate: float | None = None,
                 protocol: EpisodeProtocol = EpisodeProtocol.UNTIL_DONE,
                 record_rate: float | None = None):
        self._start = time.perf_counter()
        self.protocol = protocol = EpisodeProtocol(protocol)
        scenario, task, seed, condition = trial.scenario, trial.task, trial.seed, trial.condition
        self.trial, self.policy = trial, policy
        self.scenario, self.task, self.seed, self.condition = scenario, task, seed, condition
        policy.reset(task.instruction, seed)
        # Built before the folder is made: a scenario the station refuses
        # leaves nothing behind. The recorder joins the listener once it exists.
        self._timed = TimedListener(EpisodeListener())
        self._counter = CollisionCounter(self._timed) if len(scenario.arms) > 1 else None
        # Samples only with a folder to hold them.
        record_rate = record_rate if out_dir is not None else None
        self.harness = build_harness(scenario, task, policy, self._counter or self._timed,
                                     meshcat=meshcat, protocol=protocol, record_rate=record_rate)
        self.recorder = None
        if out_dir is not None:
            metadata = {
                "scenario": scenario_path, "task": task.name, "instruction": task.instruction,
                "condition": condition, "protocol": protocol.value,
                "policy": policy.name, "seed": seed,
                "arms": {a.name: {"embodiment": a.embodiment.name,
                                  "controller": controller_name(a.controller)}
                         for a in scenario.arms},
                "placement": {name: {"translation": X.translation().tolist(),
                                     "rpy": X.rotation().ToRollPitchYaw().vector().tolist()}
                              for name, X in trial.placement.items()},
                "cameras": [c.name for c in scenario.cameras],
                **({"record_rate": record_rate} if record_rate else {}),
            }
            try:
                # Held: a stop while the folder is being made is raised once the
                # recorder exists, and the recorder closes the folder as interrupted.
                with interrupts.held():
                    self.recorder = EpisodeRecorder(out_dir, metadata, progress=progress,
                                                    views=[c.name for c in scenario.cameras])
            except KeyboardInterrupt as stop:
                self._interrupted(stop)
                raise
            self._timed.inner = self.recorder
        elif progress is not None:
            self._timed.inner = ProgressOnly(progress)
        # Model policies log every call and plan change.
        policy.attach_logs(*((self.recorder.log_call, self.recorder.log_event)
                             if self.recorder else (_discard, _discard)))
        self.out_dir = out_dir
        self._result: EpisodeResult | None = None
        try:
            self.context = self.harness.diagram.CreateDefaultContext()
            if self._counter is not None:
                self._counter.attach(self.harness.collisions, self.context)
            station = self.harness.station
            plant_context = station.plant.GetMyMutableContextFromRoot(self.context)
            for name, X in trial.placement.items():
                instance, body = name.split("::")
                station.plant.SetFreeBodyPose(plant_context, station.plant.GetBodyByName(
                    body, station.plant.GetModelInstanceByName(instance)), X)
            for arm in scenario.arms:
                station.set_arm_home(self.context, arm.name)
            self.simulator = Simulator(self.harness.diagram, self.context)
            if realtime_rate is not None or meshcat is not None:
                self.simulator.set_target_realtime_rate(realtime_rate or 1.0)
            self.simulator.Initialize()
            self._built = time.perf_counter()
            _render_views(station, self.context)
        except BaseException as e:
            self._interrupted(e)
            raise
        self._loop_start = time.perf_counter()
        self._loop_seconds = 0.0
        cfg = scenario.decision
        self.horizon = cfg.horizon(step_cap(task, scenario, policy),
                                   task.settle_time(cfg.done_settle_time))

    def __enter__(self) -> "EpisodeSession":
        return self

    def __exit__(self, kind, error, tb) -> None:
        try:
            if error is not None:
                self._interrupted(error)
            elif self._result is None:
                self._interrupted(None)
        finally:
            close = getattr(self.policy, "close", None)   # a duck-typed joint policy may lack it
            if close is not None:
                close()

    @property
    def decision_context(self):
        return self.harness.decision.GetMyContextFromRoot(self.context)

    def outcome(self) -> EpisodeOutcome | None:
        return self.harness.decision.outcome(self.decision_context)

    def history(self, arm: str | None = None):
        """The executed units of `arm` (of the only arm when None)."""
        return self.harness.decision.history(self.decision_context, arm)

    def steps(self) -> int:
        return self.harness.decision.steps(self.decision_context)

    def advance(self, until: float | None = None) -> bool:
        """Simulate until the episode ends (True), the policy pauses or
        simulated time `until` is reached (False)."""
        target = self.horizon if until is None else min(until, self.horizon)
        start = time.perf_counter()
        # The DecisionSystem reports termination (the end, or a pause), which ends AdvanceTo.
        self.simulator.AdvanceTo(target)
        self._loop_seconds += time.perf_counter() - start
        return self.outcome() is not None or self.context.get_time() >= self.horizon - 1e-9

    def frames(self) -> dict[str, np.ndarray]:
        """Every camera's image at the current time (RGB, HxWx3 uint8)."""
        station = self.harness.station
        station_context = station.diagram.GetMyContextFromRoot(self.context)
        return {camera: np.array(station.diagram.GetOutputPort(ports.camera_port(camera))
                                 .Eval(station_context).data[:, :, :3], copy=True)
                for camera in station.camera_names}

    def finish(self) -> EpisodeResult:
        """The episode's result; closes the episode folder as finished."""
        if self._result is not None:
            return self._result
        harness, context = self.harness, self.context
        outcome = self.outcome()
        if outcome is None:
            outcome = EpisodeOutcome("sim_horizon", False, self.steps(), context.get_time(),
                                     "the simulation horizon ran out before the episode ended")
        if (outcome.reason == END_POLICY_ERROR
                and self.policy.infrastructure_failure is not None):
            outcome = dataclasses.replace(outcome, reason=END_INFRASTRUCTURE)
        world = harness.monitor.world_state(harness.monitor.GetMyContextFromRoot(context))
        final_state = {
            "bodies": {name: {"xyz": X.translation().round(4).tolist(),
                              "rpy_deg": np.degrees(X.rotation().ToRollPitchYaw().vector()).round(1).tolist(),
                              "speed": round(world.speeds[name], 4)}
                       for name, X in world.poses.items()},
            "tcp_xyz": world.tcp.translation().round(4).tolist(),
            "gripper_width": round(world.gripper_width, 4)}
        policy = self.policy
        self._result = EpisodeResult(
            success=outcome.success, reason=outcome.reason, steps=outcome.steps,
            sim_time=outcome.time, wall_time=time.perf_counter() - self._start,
            detail=outcome.detail,
            shortest_steps=policy.shortest_steps,
            policy_stats=policy.stats(),
            final_state=final_state,
            out_dir=str(self.out_dir) if self.out_dir else None,
            renderer=harness.station.renderer,
            collisions=self._counter.total() if self._counter is not None else None,
            protocol=self.protocol.value,
            timing={"build": self._built - self._start,
                    "first_frame": self._loop_start - self._built,
                    "loop": self._loop_seconds,
                    "recording": self._timed.seconds})
        if self.recorder is not None:
            self.recorder.close(self._result.to_dict())
        return self._result

    def _interrupted(self, error: BaseException | None) -> None:
        if self.recorder is None:
            return
        detail = f"{type(error).__name__}: {error}" if error is not None else (
            "closed before the episode ended")
        # A write failure stops the episode like a signal does, marked as what it was.
        status = "write_error" if isinstance(error, RecordingError) else "interrupted"
        try:
            self.recorder.close({"success": False, "reason": status, "detail": detail},
                                status=status)
        except RecordingError:
            if error is None:
                raise
            # the disk is full: `error` is the failure to report


def _render_views(station: SimStation, context) -> None:
    """Render every camera once at the start state: the renderer's first frame
    (VTK sets up its pipelines) is paid here, outside the loop, and the first
    decision reuses the cached image."""
    station_context = station.diagram.GetMyContextFromRoot(context)
    for camera in station.camera_names:
        station.diagram.GetOutputPort(ports.camera_port(camera)).Eval(station_context)


def _discard(record) -> None:
    pass
