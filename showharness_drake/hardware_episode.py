"""One episode on real devices: the harness diagram of episode.py around a HardwareStation.

    DecisionSystem --action--> SemanticInterpreter --ee_pose_command / gripper_command--> HardwareStation
          ^                                                                                  |  drivers
          +------------------ images, proprioception, step results <--------------------------+

The same DecisionSystem and SemanticInterpreter as in simulation, wired by the
same port names. What differs:

- No task-success monitor: nothing on a real rig knows where the objects are.
  The `task_success` input is a constant 0, so an episode ends on DONE, the
  step cap, a policy error or a driver fault, and its `success` is None
  (unknown) until a person judges it from the recorded frames.
- The Simulator is paced at real time, or at the pace of a device whose own
  clock runs slower (franky-sim under load; station/hardware/pacing.py): it
  advances one station period at a time, each at least a period of that
  time. A policy call blocks the loop
  while the arms hold their setpoints in their drivers' threads; afterwards
  the pacing restarts from now, so the loop does not race through the time
  the call took, and every settle check and time budget stays in step with
  the devices (simulated time then trails wall time by the policy's thinking).
- The lifecycle: connect (moves nothing) -> one confirmation -> enable ->
  open the hands (the harness starts open, as in simulation) -> run -> close,
  always. Ctrl-C / SIGTERM hold every arm, close the episode folder
  (the unit in flight is written as a row marked cut short) and re-raise, so
  the command exits 130/143. A driver fault holds every arm and closes the
  folder the same way, marked `driver_fault`.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Callable

import numpy as np
from pydrake.systems.analysis import Simulator, SimulatorStatus
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from showharness_drake import interrupts
from showharness_drake.agent.decision import ArmBinding, DecisionSystem, pose_vector
from showharness_drake.agent.policy import Policy
from showharness_drake.data.recorder import EpisodeRecorder
from showharness_drake.episode import END_INFRASTRUCTURE, EpisodeResult, wire_arm
from showharness_drake.episode_listeners import ProgressOnly
from showharness_drake.interpreter import SemanticInterpreter
from showharness_drake.protocol import EpisodeProtocol
from showharness_drake.records import END_DONE, END_POLICY_ERROR, EpisodeListener, StepRecord
from showharness_drake.scenario import Scenario, controller_name
from showharness_drake.station import ports
from showharness_drake.station.factory import make_station
from showharness_drake.station.hardware.drivers import ArmState, DriverFault
from showharness_drake.station.hardware.pacing import DeviceClock
from showharness_drake.station.hardware.station import HardwareStation
from showharness_drake.station.safety_projection import arm_unit_motion
from showharness_drake.tasks.task_types import TaskSpec

END_DRIVER_FAULT = "driver_fault"
END_HORIZON = "horizon"


class ConfirmationDeclined(RuntimeError):
    """The person did not confirm the first motion; nothing moved."""


@dataclasses.dataclass
class HardwareHarness:
    diagram: object
    station: HardwareStation
    interpreters: dict[str, SemanticInterpreter]
    decision: DecisionSystem


def build_hardware_harness(scenario: Scenario, task: TaskSpec, policy: Policy,
                           station: HardwareStation,
                           listener: EpisodeListener | None = None) -> HardwareHarness:
    if policy.privileged:
        raise ValueError(f"policy {policy.name!r} reads the simulator's object poses; a hardware "
                         "station has none (use a policy that looks at the cameras)")
    if getattr(policy, "depth_views", ()):
        raise ValueError(f"policy {policy.name!r} reads depth from {list(policy.depth_views)}; "
                         "the hardware cameras give colour frames only")
    if task.arms is not None and sorted(task.arms) != sorted(scenario.arm_names):
        raise ValueError(f"task {task.name!r} is written for arms {list(task.arms)}; "
                         f"the scenario has {scenario.arm_names}")
    config = dataclasses.replace(scenario.decision,
                                 max_steps=task.step_cap(scenario.decision.max_steps))
    builder = DiagramBuilder()
    st = builder.AddNamedSystem("station", station)
    decision = builder.AddNamedSystem("decision", DecisionSystem(
        policy, [ArmBinding(a.name, a.embodiment, len(a.arm_joints)) for a in scenario.arms],
        config, station.camera_names, task.instruction, listener=listener,
        protocol=EpisodeProtocol.UNTIL_DONE))
    # Success is unknown on hardware: the check never holds.
    unknown = builder.AddNamedSystem("task_success_unknown", ConstantVectorSource([0.0]))
    builder.Connect(unknown.get_output_port(), decision.GetInputPort("task_success"))
    interpreters = {}
    for arm in scenario.arms:
        reach = None
        if arm.embodiment.check_reach:
            # The simulated harness's check: the same plan, limits and collision model.
            reach = arm_unit_motion(scenario, arm).reach_check()
        # Half a publish period after the DecisionSystem: the station forwards
        # a new setpoint at its next update.
        interpreter = interpreters[arm.name] = builder.AddNamedSystem(
            f"{arm.name}.interpreter", SemanticInterpreter(
                arm.embodiment, arm.name, update_period=config.check_period,
                update_offset=station.publish_period / 2, reach_check=reach,
                num_joints=len(arm.arm_joints)))
        wire_arm(builder, arm.name, st, interpreter, decision)
    for camera in station.camera_names:
        builder.Connect(st.GetOutputPort(ports.camera_port(camera)),
                        decision.GetInputPort(ports.camera_port(camera)))
    diagram = builder.Build()
    diagram.set_name("showharness_hardware")
    return HardwareHarness(diagram, station, interpreters, decision)


def describe_state(states: dict[str, ArmState]) -> list[str]:
    """One line per arm: tool pose, gripper width, joints (what --dry-run and the prompt show)."""
    lines = []
    for name, s in states.items():
        xyz = s.X_WT.translation()
        rpy = np.degrees(s.X_WT.rotation().ToRollPitchYaw().vector())
        lines.append(f"{name}: tool xyz [{xyz[0]:.4f} {xyz[1]:.4f} {xyz[2]:.4f}] m  "
                     f"rpy [{rpy[0]:.1f} {rpy[1]:.1f} {rpy[2]:.1f}] deg  "
                     f"gripper {s.gripper_width:.4f} m  "
                     f"q [{' '.join(f'{v:.3f}' for v in s.q)}] rad")
    return lines


class HardwareEpisode:
    """One episode on the devices a hardware scenario names.

        episode = HardwareEpisode(scenario, task, policy, out_dir)   # builds; no device I/O
        result = episode.run(confirm)        # connect, confirm, enable, run, close

    `confirm(states)` is called once, after the devices are connected and
    before anything moves, with every arm's state; False declines (nothing
    moves, no episode folder). None: no confirmation (--yes).

    Driven in pieces, as GUMI does (the same calls as EpisodeSession's):

        with HardwareEpisode(...) as episode:
            episode.open(confirm)            # connect, confirm, enable, open the hands
            while not episode.advance(until):  # False: the policy paused, or `until`
                ...                          # the arms hold their setpoints meanwhile
            result = episode.finish()        # closes the folder and the devices

    Leaving the `with` block unfinished (an exception, Ctrl-C, a page that
    started another episode) holds every arm, closes the folder (the unit in
    flight a row marked cut short) and closes the devices.

    `station`: an already connected station whose devices outlive the episode
    (GUMI keeps them from one episode to the next: a Piper's motors would go
    off at every close). Its owner connected it and confirmed the first motion
    and closes it; this episode enables it again (clearing what a fault left),
    and holds every arm when it ends instead of closing."""

    def __init__(self, scenario: Scenario, task: TaskSpec, policy: Policy,
                 out_dir: Path | None, scenario_path: str = "", seed: int = 0, progress=None,
                 station: HardwareStation | None = None):
        # The task's embodiment overrides (block_stacking's 1 cm step), as the
        # policy made from its trial plays them; no scene: the rig's is real.
        if task.embodiment_overrides:
            scenario = scenario.with_embodiments(**task.embodiment_overrides)
        self.scenario, self.task, self.policy, self.seed = scenario, task, policy, seed
        self.out_dir, self.scenario_path, self.progress = out_dir, scenario_path, progress
        policy.reset(task.instruction, seed)
        self._owns_devices = station is None
        self.station: HardwareStation = station or make_station(scenario)
        self._listener = _StepAnnotator(self.station)
        self.harness = build_hardware_harness(scenario, task, policy, self.station, self._listener)
        self.recorder: EpisodeRecorder | None = None
        self.context = self.simulator = None
        self._clock: DeviceClock | None = None     # set by open()
        self._connected = self._closed = False
        self._start = self._loop_start = 0.0
        self._result: EpisodeResult | None = None
        cfg = scenario.decision
        self.horizon = cfg.horizon(task.step_cap(cfg.max_steps),
                                   task.settle_time(cfg.done_settle_time))

    # -- the whole run -----------------------------------------------------------------
    def run(self, confirm: Callable[[dict[str, ArmState]], bool] | None = None) -> EpisodeResult:
        with self:
            self.open(confirm)
            if not self.advance():
                raise RuntimeError(f"policy {self.policy.name!r} paused the episode "
                                   "(AwaitingInput): drive it through GUMI instead")
            return self.finish()

    def __enter__(self) -> "HardwareEpisode":
        return self

    def __exit__(self, kind, error, tb) -> None:
        if self._result is None and not self._closed:
            self._abandon(error)

    # -- in pieces ---------------------------------------------------------------------
    def open(self, confirm: Callable[[dict[str, ArmState]], bool] | None = None) -> None:
        """Connect, confirm, enable, open the hands, open the folder: ready to advance."""
        self._start = time.perf_counter()
        station = self.station
        if self._owns_devices:
            station.connect()
            self._connected = True
            states, _ = station.readings()
            if confirm is not None and not confirm(states):
                raise ConfirmationDeclined("the first motion was not confirmed; nothing moved")
        else:
            if confirm is not None:
                raise ValueError("the owner of a shared station confirms the first motion")
            self._connected = True
        station.enable()
        station.open_hands()
        self._open_recorder()
        self.context = self.harness.diagram.CreateDefaultContext()
        self._listener.attach(self.context)
        station.latch(self.context)
        self.simulator = Simulator(self.harness.diagram, self.context)
        self.simulator.Initialize()
        self._clock = DeviceClock(station.arm_drivers.values())
        self._loop_start = time.perf_counter()

    def advance(self, until: float | None = None) -> bool:
        """Advance one station period at a time, each taking at least that long
        in wall time (or device time, the slower), until the episode ends, a driver faults or the horizon
        runs out (True), or the policy pauses or simulated time `until` is
        reached (False). Running late (a policy call blocked the loop), the
        next period starts from now rather than catching up: periods run back
        to back would latch the same device reading twice, and a moving arm
        would look still. A pause starts the pacing afresh the same way."""
        decision, station = self.harness.decision, self.station
        simulator, context = self.simulator, self.context
        period = station.publish_period
        decision_context = decision.GetMyContextFromRoot(context)
        target = self.horizon if until is None else min(until, self.horizon)
        clock = self._clock
        due = clock.now()
        while context.get_time() < target - 1e-9:
            before = context.get_time()
            status = simulator.AdvanceTo(min(before + period, target))
            if decision.outcome(decision_context) is not None or station.fault(context):
                return True
            if status.reason() == SimulatorStatus.ReturnReason.kReachedTerminationCondition:
                return False       # paused: the policy has no decision yet
            due += context.get_time() - before     # a last piece shorter than a period
            if clock.now() < due:
                clock.wait_until(due)
            else:
                due = clock.now()
        return context.get_time() >= self.horizon - 1e-9

    def check_while_paused(self) -> bool:
        """While the policy has no decision (nothing advances): True when a
        device faulted, which ends the episode as a fault would mid-unit."""
        return bool(self.station.check(self.context))

    def frames(self) -> dict[str, np.ndarray]:
        """What every camera sees now (RGB), straight from its driver: live
        also while the policy thinks. A camera that stalled is left out (the
        episode's own check ends the episode on it), as is one already closed."""
        frames = {}
        for name in self.station.camera_names:
            try:
                frames[name] = self.station.camera_drivers[name].latest(wait=False)
            except DriverFault:     # stalled, failed, or closed with the episode
                pass
        return frames

    def finish(self) -> EpisodeResult:
        """The episode's result; closes the folder as finished, then the devices."""
        if self._result is None:
            self._result = self._finish(self._start, self._loop_start)
            self._close_devices()
        return self._result

    def _abandon(self, error: BaseException | None) -> None:
        """Hold every arm, close the folder with the unit in flight cut short, close the devices."""
        if self._connected:
            self.station.hold()
        try:
            self._cut_short(error)
        finally:
            self._close_devices()

    def _close_devices(self) -> None:
        """Close the devices this episode opened; a shared station's arms hold instead."""
        if self._closed:
            return
        self._closed = True
        with interrupts.held():   # a second Ctrl-C waits until every device is closed
            if self._owns_devices:
                self.station.close()
            else:
                self.station.hold()

    def _open_recorder(self) -> None:
        if self.out_dir is None:
            self._listener.inner = ProgressOnly(self.progress) if self.progress else EpisodeListener()
            return
        scenario = self.scenario
        self.recorder = EpisodeRecorder(self.out_dir, {
            "scenario": self.scenario_path, "task": self.task.name,
            "instruction": self.task.instruction, "condition": "default",
            # No success check reads a real scene: the episode always runs until DONE.
            "protocol": EpisodeProtocol.UNTIL_DONE.value,
            "policy": self.policy.name, "seed": self.seed,
            "station": self.station.kind,
            "drivers": self.station.versions(),
            "arms": {a.name: {"embodiment": a.embodiment.name,
                              "controller": controller_name(a.controller),
                              "driver": self.station.arm_drivers[a.name].kind}
                     for a in scenario.arms},
            "cameras": [c.name for c in scenario.cameras],
        }, views=[c.name for c in scenario.cameras], progress=self.progress)
        self._listener.inner = self.recorder
        self.policy.attach_logs(self.recorder.log_call, self.recorder.log_event)

    # -- endings -----------------------------------------------------------------------
    def _finish(self, start: float, loop_start: float) -> EpisodeResult:
        context, decision = self.context, self.harness.decision
        outcome = decision.outcome(decision.GetMyContextFromRoot(context))
        fault = self.station.fault(context)
        if fault:
            self._write_in_flight(f"driver fault: {fault}")
            reason, detail = END_DRIVER_FAULT, fault
            steps, sim_time = decision.steps(decision.GetMyContextFromRoot(context)), context.get_time()
        elif outcome is None:
            reason, detail = END_HORIZON, "the time horizon ran out before the episode ended"
            steps, sim_time = decision.steps(decision.GetMyContextFromRoot(context)), context.get_time()
        else:
            reason, detail, steps, sim_time = outcome.reason, outcome.detail, outcome.steps, outcome.time
            if reason == END_DONE:
                detail = ("the policy said DONE; success is unknown on hardware (no task check "
                          "reads the scene): judge it from the episode's frames")
            if (reason == END_POLICY_ERROR
                    and self.policy.infrastructure_failure is not None):
                reason = END_INFRASTRUCTURE
        measured = self.station.measured(context)
        final_state = {name: {"tcp_xyz": s.X_WT.translation().round(4).tolist(),
                              "gripper_width": round(float(s.gripper_width), 4)}
                       for name, s in measured.items()}
        policy = self.policy
        result = EpisodeResult(
            success=None, reason=reason, steps=steps, sim_time=sim_time,
            wall_time=time.perf_counter() - start, detail=detail,
            policy_stats=policy.stats(),
            final_state=final_state, out_dir=str(self.out_dir) if self.out_dir else None,
            timing={"connect_and_build": loop_start - start,
                    "loop": time.perf_counter() - loop_start})
        if self.recorder is not None:
            self.recorder.close(dict(result.to_dict(), refusals=self._listener.all_refusals()),
                                status=END_DRIVER_FAULT if fault else "finished")
        return result

    def _cut_short(self, error: BaseException | None) -> None:
        """Close the episode folder after an exception (Ctrl-C, SIGTERM, an
        error) or, with None, when it is left before its end: the unit in
        flight becomes a row marked cut short."""
        if self.recorder is None:
            return
        if error is None:
            status, detail = "interrupted", "closed before the episode ended"
        else:
            status = "interrupted" if isinstance(error, KeyboardInterrupt) else "error"
            detail = f"{type(error).__name__}: {error}"
        try:
            self._write_in_flight(detail)
        finally:
            self.recorder.close({"success": None, "reason": status, "detail": detail,
                                 "refusals": self._listener.all_refusals()}, status=status)

    def _write_in_flight(self, why: str) -> None:
        if self.context is None:
            return
        decision = self.harness.decision
        measured = self.station.measured(self.context)
        for record in decision.in_flight(decision.GetMyContextFromRoot(self.context)):
            state = measured[record.arm]
            self._listener.on_step_end(dataclasses.replace(
                record, settle_time=self.context.get_time() - record.time, timed_out=True,
                ee_pose_after=pose_vector(state.X_WT), gripper_width_after=float(state.gripper_width),
                info=dict(record.info, cut_short=why)))


class _StepAnnotator(EpisodeListener):
    """Forwards to `inner` (the recorder) and adds to each step row the
    commands a driver refused while its unit ran."""

    def __init__(self, station: HardwareStation):
        self.inner: EpisodeListener = EpisodeListener()
        self._station = station
        self._context = None
        self._reported: set[int] = set()   # indices of the refusals already on a row

    def attach(self, root_context) -> None:
        self._context = root_context

    def all_refusals(self) -> list[dict]:
        if self._context is None:
            return []
        return [dataclasses.asdict(r) for r in self._station.refusals(self._context)]

    def on_decision(self, record: StepRecord, frames) -> None:
        self.inner.on_decision(record, frames)

    def on_step_end(self, record: StepRecord) -> None:
        refusals = self._station.refusals(self._context) if self._context is not None else ()
        mine = [i for i, r in enumerate(refusals) if r.arm == record.arm and i not in self._reported]
        if mine:
            self._reported.update(mine)
            record = dataclasses.replace(record, info=dict(
                record.info, driver_refused=[refusals[i].message for i in mine]))
        self.inner.on_step_end(record)

    def on_episode_end(self, outcome, frames) -> None:
        self.inner.on_episode_end(outcome, frames)
