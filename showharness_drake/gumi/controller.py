"""The simulation side of GUMI: one thread owns the EpisodeSession; the web
handlers talk to it only through its command queue and read what it
publishes (the state and one JPEG per camera).

While units execute, the thread advances the session in slices of simulated
time and publishes the views after each (at most `max_fps` a second), paced so
simulated time runs at `rate` times wall time; while the person thinks, the
simulation is paused (the policy raised AwaitingInput) and the thread sleeps
on the queue.

On a rig of several arms every decision is one unit per arm: the units a
command addresses to an arm (or, unaddressed, to the selected arm) go to that
arm one decision each, and an arm with fewer units holds STILL meanwhile.

On a hardware scenario the episode is a HardwareEpisode (the same calls):
time runs at wall-clock pace, the arms hold their setpoints while the person
thinks, and the views stay live meanwhile (refreshed every IDLE_REFRESH s
from the cameras, when the devices are also checked: a fault while the
person thinks ends the episode then). The devices are connected once (by
the command, which confirms the first motion on them, or when the
controller starts) and closed when it stops; each episode enables the arms
and opens the hands when it opens and holds every arm when it ends, so
nothing goes limp between episodes."""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import queue
import shutil
import threading
import time
from pathlib import Path

from showharness_drake import interrupts
from showharness_drake.actions import parse_action
from showharness_drake.agent.policy import Decision
from showharness_drake.data.recorder import update_metadata
from showharness_drake.gumi.keys import Unit
from showharness_drake.gumi.published import Published
from showharness_drake.gumi.takeover import DRIVING, PAUSED, JointTakeoverPolicy, TakeoverPolicy
from showharness_drake.gumi.view_state import arm_state, encode_views, history_row
from showharness_drake.tasks.trial import prepare_trial

SLICE = 0.05                 # s of simulated time between two published views
IDLE_REFRESH = 0.2           # s between two live views of a hardware rig while it holds
_STOP = object()


class GumiError(ValueError):
    """A request the session cannot carry out now (the message says why)."""


@dataclasses.dataclass
class _Command:
    kind: str
    args: dict
    future: concurrent.futures.Future


class GumiController(Published):
    def __init__(self, scenario, task, out_root: Path, seed: int = 0, scenario_path: str = "",
                 condition: str = "default", make_inner_policy=None, rate: float = 1.0,
                 max_fps: float = 20.0, jpeg_quality: int = 85, devices=None,
                 wait_for_page: bool = False):
        """`devices`: a hardware rig's station, already connected (the command
        confirmed the first motion on it); the controller closes it when it
        stops. None on hardware: the controller connects when it starts.
        `wait_for_page`: in policy mode, the first episode's policy holds
        before its first unit until a page connects (page_connected())."""
        super().__init__()
        self.check_rate(scenario, rate)
        self.scenario, self.task, self.condition = scenario, task, condition
        self.scenario_path = scenario_path
        self.out_root = Path(out_root)
        self.seed = seed
        self.rate, self.max_fps, self.jpeg_quality = rate, max_fps, jpeg_quality
        # A callable (trial) -> Policy for policy mode; None: the person drives.
        self._make_inner = make_inner_policy
        self.views = [c.name for c in scenario.cameras]
        self.arms = tuple(a.name for a in scenario.arms)
        self.joint = len(self.arms) > 1
        self._selected = self.arms[0]      # the arm unaddressed units go to
        self.cap = task.step_cap(scenario.decision.max_steps)
        self._commands: queue.Queue = queue.Queue()
        self._session = None
        self._devices = devices              # a hardware rig's station, connected once
        self._policy: TakeoverPolicy | None = None
        self._rows: list[dict] = []
        self._used_folders: set[Path] = set()
        self._result = None
        self._mark = None
        self._pending_mark = None
        self._idle_waiters: list[concurrent.futures.Future] = []
        self._step_size: str | float = "fine"
        self._error = ""
        self._awaiting_page = wait_for_page and make_inner_policy is not None
        self._ready = threading.Event()
        self._start_error: BaseException | None = None
        # The stop signal that ends the session: named in the open episode's result.
        self.stop_reason: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="gumi-sim", daemon=True)

    @staticmethod
    def check_rate(scenario, rate: float) -> None:
        if scenario.is_hardware and rate != 1.0:
            raise ValueError(f"--rate {rate}: a hardware rig runs at wall-clock pace (rate 1)")

    # -- used by the web side (any thread) ---------------------------------------------------
    def start(self) -> None:
        self._thread.start()
        self._ready.wait()
        if self._start_error is not None:
            raise self._start_error

    def stop(self, timeout: float = 30.0) -> None:
        """Close the open episode (and a hardware rig's devices) and end the
        thread; on hardware it waits for the devices however long it takes."""
        self._commands.put(_STOP)
        # Short waits: a stop signal the kernel hands to another thread is
        # only acted on when this (the main) thread next runs Python code.
        deadline = None if self.scenario.is_hardware else time.monotonic() + timeout
        while self._thread.is_alive() and (deadline is None or time.monotonic() < deadline):
            self._thread.join(0.2)

    def page_connected(self) -> None:
        """A page opened its live connection: a policy waiting for one starts."""
        if self._awaiting_page:
            self.submit("page")

    def submit(self, kind: str, **args) -> concurrent.futures.Future:
        future = concurrent.futures.Future()
        self._commands.put(_Command(kind, args, future))
        return future

    # -- the sim thread ----------------------------------------------------------------------
    def _run(self) -> None:
        try:
            try:
                if self.scenario.is_hardware and self._devices is None:
                    self._connect_devices()
                self._open(self.seed)
            except BaseException as e:
                self._start_error = e
                self._ready.set()
                return
            self._ready.set()
            self._serve_commands()
        finally:
            self._close(self.stop_reason)
            for future in self._idle_waiters:
                future.cancel()
            self._close_devices()

    def _serve_commands(self) -> None:
        while True:
            busy = self._busy()
            try:
                command = (self._commands.get_nowait() if busy else
                           self._commands.get(timeout=IDLE_REFRESH if self._devices is not None
                                              else None))
            except queue.Empty:
                command = None
            if command is _STOP:
                return
            if command is not None:
                self._handle(command)
            elif not busy:
                if self._session is not None and self._result is None:
                    try:
                        self._idle()
                    except Exception as e:
                        self._stopped_by(e)
            else:
                try:
                    self._slice()
                except Exception as e:
                    self._stopped_by(e)

    def _idle(self) -> None:
        """Waiting for the person on a hardware rig: a fault now (lost feedback,
        a reflex) ends the episode at once, not at the next key; the live views."""
        if self._devices is not None and self._session.check_while_paused():
            self._end()
        self._publish()

    def _stopped_by(self, error: Exception) -> None:
        """The page says so; the folder keeps its steps."""
        self._error = f"the episode stopped: {type(error).__name__}: {error}; start a new episode"
        self._close(error)
        self._release_waiters()
        self._publish()

    def _connect_devices(self) -> None:
        """A hardware rig's devices, connected once for every episode of this
        session (the command confirmed the first motion before it started)."""
        from showharness_drake.station.factory import make_station
        self._devices = make_station(self.scenario)
        self._devices.connect()

    def _close_devices(self) -> None:
        if self._devices is not None:
            with interrupts.held():   # a second Ctrl-C waits until every device is closed
                self._devices.close()
            self._devices = None

    def _busy(self) -> bool:
        if self._session is None or self._result is not None:
            return False
        policy = self._policy
        return not (policy.waiting and policy.pending == 0 and policy.mode != DRIVING)

    def _handle(self, command: _Command) -> None:
        try:
            handler = getattr(self, f"_do_{command.kind}", None)
            if handler is None:
                raise GumiError(f"unknown command {command.kind!r}")
            wait_idle = handler(**command.args)
        except Exception as e:
            self._error = str(e)
            command.future.set_exception(e)
            self._publish()
            return
        self._error = ""
        if wait_idle and self._busy():
            self._idle_waiters.append(command.future)
        else:
            command.future.set_result(self._state_dict())
        self._publish()

    def _slice(self) -> None:
        session = self._session
        start_wall = time.perf_counter()
        t0 = session.context.get_time()
        ended = session.advance(until=t0 + SLICE)
        simulated = session.context.get_time() - t0
        ahead = simulated / self.rate - (time.perf_counter() - start_wall)
        if ahead > 0:
            time.sleep(ahead)
        if ended:
            self._end()
        now = time.perf_counter()
        if ended or not self._busy() or now - self._published >= 1.0 / self.max_fps:
            self._publish()
        if not self._busy():
            self._release_waiters()

    def _release_waiters(self) -> None:
        for future in self._idle_waiters:
            future.set_result(self._state_dict())
        self._idle_waiters.clear()

    # -- commands (sim thread) ---------------------------------------------------------------
    def _do_step(self, units: list[Unit]):
        self._require_running()
        decision = lambda unit: Decision(
            (unit.action,), unit.step if unit.step is not None else self._step_size)
        if not self.joint:
            for unit in units:
                self._policy.submit(decision(unit))
            return True
        queues = {arm: [] for arm in self.arms}
        for unit in units:
            queues[unit.arm or self._selected].append(decision(unit))
        finished = [arm for arm, queue in queues.items() if queue and arm in self._finished()]
        if finished:
            raise GumiError(f"arm {finished[0]} said DONE; it holds still until the episode ends")
        # One joint decision per unit of the longest queue; the others hold STILL.
        still = Decision((parse_action("STILL"),), self._step_size)
        for i in range(max(len(q) for q in queues.values())):
            self._policy.submit({arm: queue[i] if i < len(queue) else still
                                 for arm, queue in queues.items()
                                 if arm not in self._finished()})
        return True

    # The arguments were checked by gumi/messages.py; these check the session.
    def _do_arm(self, arm: str):
        self._selected = arm

    def _finished(self) -> set[str]:
        """The arms that said DONE this episode."""
        return {row["arm"] for row in self._rows if row["token"] == "DONE"}

    def _do_page(self):
        # Only a policy still held for the page: a pause the person chose stays.
        if self._awaiting_page:
            self._awaiting_page = False
            if self._policy is not None and self._policy.mode == PAUSED and not self._rows:
                self._policy.mode = DRIVING      # a start, not a resume: no event

    def _do_step_size(self, value: str | float):
        self._step_size = value

    def _do_mode(self, mode: str):
        self._require_running()
        try:
            self._policy.set_mode(mode)
        except ValueError as e:
            raise GumiError(str(e)) from None

    def _do_mark(self, success: bool | None = None):
        """Mark the episode (None: just save it). A running episode is ended
        with DONE first; the mark is written once it has ended."""
        if self._session is None:
            raise GumiError("no episode is open; start a new one")
        self._pending_mark = {"success": success}
        if self._result is None:
            done = Decision((parse_action("DONE"),), "fine")
            self._policy.submit({arm: done for arm in self.arms if arm not in self._finished()}
                                if self.joint else done)
            return True
        self._apply_mark()

    def _do_discard(self):
        """Delete this episode's folder and record the same seed afresh."""
        folder = self._session.out_dir if self._session else None
        self._close()
        if folder is not None and Path(folder).exists():
            shutil.rmtree(folder)
        self._open(self.seed)

    def _do_new(self, seed: int | None = None):
        self._close()
        self._open(self.seed + 1 if seed is None else seed)

    def _require_running(self) -> None:
        if self._session is None:
            raise GumiError("no episode is open; start a new one")
        if self._result is not None:
            raise GumiError(f"the episode has ended ({self._result.reason}); mark it, discard it "
                            "or start a new one")

    # -- episodes ----------------------------------------------------------------------------
    def _open(self, seed: int) -> None:
        self.seed = seed
        trial = prepare_trial(self.scenario, self.task, self.condition, seed)
        inner = self._make_inner(trial) if self._make_inner else None
        self._policy = JointTakeoverPolicy(self.arms, inner) if self.joint else TakeoverPolicy(inner)
        self._rows, self._result, self._mark, self._pending_mark = [], None, None, None
        folder = self._folder(seed)
        if self.scenario.is_hardware:
            from showharness_drake.hardware_episode import HardwareEpisode
            session = HardwareEpisode(self.scenario, self.task, self._policy, folder,
                                      scenario_path=self.scenario_path, seed=seed,
                                      progress=self._on_step,
                                      station=self._devices.over_the_same_devices())
            with contextlib.ExitStack() as on_failure:
                on_failure.push(session.__exit__)      # a failed start closes the devices
                session.open()
                on_failure.pop_all()
        else:
            from showharness_drake.episode import EpisodeSession
            session = EpisodeSession(trial, self._policy, folder,
                                     scenario_path=self.scenario_path, progress=self._on_step)
            session.__enter__()
        self._session = session
        if self._awaiting_page:     # no one watches yet: hold before the first unit (after reset)
            self._policy.mode = PAUSED
        session.recorder.metadata["gumi"] = {"mode": "policy" if inner else "human"}
        self._publish()

    def _folder(self, seed: int) -> Path:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        base = self.out_root / f"{self.task.name}_{stamp}_seed{seed}"
        folder, n = base, 1
        # Also skip this session's earlier names: a discarded folder is gone, and
        # its re-recording within the same second must not take its name.
        while folder.exists() or folder in self._used_folders:
            n += 1
            folder = base.with_name(f"{base.name}_{n}")
        self._used_folders.add(folder)
        return folder

    def _on_step(self, record) -> None:
        self._rows.append(history_row(record, self._policy.name))

    def _end(self) -> None:
        self._result = self._session.finish()
        if self._pending_mark is not None:
            self._apply_mark()

    def _apply_mark(self) -> None:
        self._mark, self._pending_mark = self._pending_mark, None
        if self._mark["success"] is None:
            return
        update_metadata(self._session.out_dir, mark={
            "success": self._mark["success"], "by": "human",
            "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")})

    def _close(self, error: BaseException | None = None) -> None:
        """Close the open episode: unfinished, as interrupted, or as failed with `error`."""
        if self._session is not None:
            self._session.__exit__(type(error) if error else None, error,
                                   error.__traceback__ if error else None)
            self._session = None

    # -- publishing --------------------------------------------------------------------------
    def _state_dict(self) -> dict:
        session, policy = self._session, self._policy
        result = self._result
        outcome = None
        if result is not None:
            outcome = {"reason": result.reason, "success": result.success, "detail": result.detail}
        arms = {arm: self._arm_state(arm) for arm in self.arms}
        return {
            "task": self.task.name, "instruction": self.task.instruction, "seed": self.seed,
            "station": "hardware" if self.scenario.is_hardware else "simulation",
            "episode": str(session.out_dir) if session else None,
            "step": self._rows[-1]["step"] + 1 if self._rows else 0, "cap": self.cap,
            "views": self.views, "arms": arms, "arm": self._selected,
            "running": session is not None and result is None,
            "executing": self._busy(), "queued": policy.pending if policy else 0,
            "mode": policy.mode if policy else None,
            "policy": policy.inner.name if policy and policy.inner else None,
            "step_size": self._step_size, "gripper_width": arms[self._selected]["gripper_width"],
            "time": session.context.get_time() if session else None,
            "last": self._rows[-1] if self._rows else None, "history": list(self._rows),
            "outcome": outcome, "mark": self._mark, "error": self._error,
            "waiting_for_page": self._awaiting_page}

    def _arm_state(self, arm: str) -> dict:
        human = self._policy.human if self._policy else None
        observation = None
        if human is not None:
            observation = (human.last_observations.get(arm) if self.joint
                           else human.last_observation)
        return arm_state(self._rows, arm, observation)

    def _publish(self) -> None:
        jpegs = self._jpegs
        if self._session is not None:
            jpegs = encode_views(self._session.frames(), self.jpeg_quality, self._jpegs)
        self._put(self._state_dict(), jpegs)
