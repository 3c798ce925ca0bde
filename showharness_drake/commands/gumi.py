"""`showharness gumi`: play the robot from a browser; record demonstrations."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

from showharness_drake.actions import ActionParseError
from showharness_drake.commands.common import (
    add_ft_options, add_scenario_option, add_scenario_text_option, check_plugins_option,
    confirm_first_motion, ft_options, say)
from showharness_drake.commands.vlm_flags import add_vlm_flags, vlm_settings_from_args
from showharness_drake.config_errors import ConfigError


def add_parser(sub) -> None:
    gu = sub.add_parser("gumi", help="play the robot from a browser; record demonstrations",
                        description="Serve GUMI, the browser interface: keys W/S/A/D/Q/E move, "
                                    "Z/X rotate, G/R grasp/release, F = STILL, Enter = DONE, "
                                    "C toggles coarse/fine; a text box takes chunks such as "
                                    "'w*3 a g'. On a two-arm rig Tab or 1/2 selects the arm "
                                    "the keys drive (the other holds STILL) and chunks may "
                                    "address arms: 'left: w*3 g; right: a'. "
                                    "With --policy a policy drives and the person can pause "
                                    "and take over. HTTP API: POST /api/step, GET /api/state, "
                                    "GET /snapshot/<view> (see /docs).")
    add_scenario_option(gu)
    add_scenario_text_option(gu)
    gu.add_argument("--task", default="block_to_plate", help="a task of the suites (docs/tasks.md)")
    gu.add_argument("--seed", type=int, default=0, help="the first episode's seed")
    gu.add_argument("--condition", default="default", help="an environment condition, as in sim")
    gu.add_argument("--out", default="runs/gumi", help="folder for the episode folders")
    gu.add_argument("--host", default="127.0.0.1",
                    help="address to bind (anything but loopback requires a token)")
    gu.add_argument("--port", type=int, default=8765, help="port (0: any free one)")
    gu.add_argument("--token", help="the token every request must carry (generated off loopback)")
    gu.add_argument("--rate", type=float, default=1.0,
                    help="simulated seconds per wall second while units execute (a hardware "
                         "rig: wall-clock pace only)")
    gu.add_argument("--yes", action="store_true",
                    help="a hardware rig: start moving without the confirmation prompt")
    gu.add_argument("--policy", default="human",
                    help="human (default), or a policy of the registry to watch and take over: oracle, vlm, "
                         "random, scripted, ...")
    gu.add_argument("--tokens", nargs="+", help="units for --policy scripted")
    gu.add_argument("--autostart", action="store_true",
                    help="with --policy: drive at once; default: the policy holds before its "
                         "first unit until a page connects")
    vlm = gu.add_argument_group("--policy vlm")
    add_vlm_flags(vlm, profile=True)
    add_ft_options(gu)
    gu.set_defaults(func=cmd_gumi)


def cmd_gumi(args) -> int:
    import secrets

    from showharness_drake.eval.suites import check_condition
    from showharness_drake.paths import resolve_scenario
    from showharness_drake.scenario import load_scenario
    from showharness_drake.station.hardware.drivers import DriverFault
    from showharness_drake.station.ports import PortContractError
    from showharness_drake.station.parsing import StationBuildError
    from showharness_drake.tasks.registry import UnknownTaskError, get_task

    try:
        from showharness_drake.gumi.controller import GumiController
        from showharness_drake.gumi.messages import MAX_SEED
        from showharness_drake.gumi.server import is_loopback, serve
    except ImportError as e:
        from showharness_drake.extras import install_hint
        print(f"error: gumi needs FastAPI and uvicorn ({e}); {install_hint('gumi')}",
              file=sys.stderr)
        return 2
    if not 0 <= args.seed <= MAX_SEED:
        print(f"error: --seed must be an integer 0..{MAX_SEED}, got {args.seed}", file=sys.stderr)
        return 2
    token = args.token
    if not is_loopback(args.host) and not token:
        token = secrets.token_urlsafe(16)
        print(f"--host {args.host} is not loopback: every request must carry a token; "
              f"generated one: {token}", flush=True)
    if args.rate <= 0:
        print(f"error: --rate must be positive, got {args.rate}", file=sys.stderr)
        return 2
    try:
        if args.tokens and args.policy != "scripted":
            raise ValueError(f"--tokens plays only with --policy scripted, not --policy {args.policy}")
        check_plugins_option(args)
        scenario_path = resolve_scenario(args.scenario)
        scenario = load_scenario(scenario_path, args.scenario_text)
        task = get_task(args.task)
        check_condition(args.condition, task.name)
        if scenario.is_hardware and args.condition != "default":
            raise ValueError(f"--condition {args.condition}: conditions are for the simulation; "
                             "a hardware rig runs the default")
        make_policy = _gumi_policy_factory(args, scenario, task)
        GumiController.check_rate(scenario, args.rate)    # before any device is touched
        devices = _connected_and_confirmed(scenario, args.yes) if scenario.is_hardware else None
        if devices is False:
            say("the first motion was not confirmed; nothing moved")
            return 1
        try:
            controller = GumiController(scenario, task, Path(args.out), seed=args.seed,
                                        scenario_path=str(scenario_path), condition=args.condition,
                                        make_inner_policy=make_policy, rate=args.rate,
                                        devices=devices,
                                        wait_for_page=not args.autostart)
        except BaseException:
            if devices is not None:
                devices.close()
            raise
        try:
            controller.start()
        except BaseException:   # Ctrl-C or a fault while the first episode opens
            _stop_holding_signals(controller)
            raise
    except (ConfigError, UnknownTaskError, ActionParseError, StationBuildError,
            PortContractError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except DriverFault as e:          # a device that does not answer, before the page opens
        say(f"error: {e}")
        return 1
    stop = None
    try:
        serve(controller, args.host, args.port, token,
              on_ready=lambda url: print(f"GUMI: open {url}  (episodes -> {args.out}; "
                                         f"{_start_note(args)}Ctrl-C to stop)", flush=True))
    except OSError as e:
        _stop_holding_signals(controller)
        print(f"error: --host {args.host} --port {args.port}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        stop = e                     # uvicorn shut down cleanly first, then re-raised it
    except BaseException:
        _stop_holding_signals(controller)
        raise
    status = _stop_holding_signals(controller)
    with contextlib.suppress(OSError):      # after SIGHUP the terminal may be gone
        print("GUMI stopped; the open episode folder was closed", flush=True)
    return status or _stopped_status(stop)


def _start_note(args) -> str:
    if args.policy == "human" or args.autostart:
        return ""
    return f"{args.policy} starts when a page connects; "


def _stopped_status(stop: KeyboardInterrupt | None) -> int:
    """128 + N for a stop signal, Ctrl-C too (130), as every command exits
    (docs/usage.md); 0 when the server ended without one."""
    from showharness_drake import interrupts
    return 0 if stop is None else interrupts.exit_status(stop)


def _connected_and_confirmed(scenario, yes: bool):
    """The rig's station, connected once for the whole session, after every
    arm's state was shown and the first motion confirmed (`yes`: not asked);
    False, with the devices closed, when the person declines."""
    from showharness_drake.station.factory import make_station

    station = make_station(scenario)
    try:
        station.connect()
        states, _ = station.readings()
        if yes or confirm_first_motion(states):
            return station
    except BaseException:
        station.close()
        raise
    station.close()
    return False


def _stop_holding_signals(controller) -> int:
    """Stop GUMI with stop signals held: a second Ctrl-C waits until the open
    folder and every device are closed. 0, or 128 + the signal it deferred."""
    from showharness_drake import interrupts
    try:
        with interrupts.held():
            controller.stop()
    except interrupts.Interrupted as e:
        return interrupts.exit_status(e)
    return 0


def _gumi_policy_factory(args, scenario, task):
    """None (a person drives) or trial -> the policy the person watches; built
    once now so that a bad policy or backend fails before the page opens."""
    if args.policy == "human":
        return None
    from showharness_drake.agent.backends.base import BackendError
    from showharness_drake.agent.plugins import UnknownPluginError
    from showharness_drake.policy_registry import UnknownPolicyError, make_policy
    from showharness_drake.tasks.trial import prepare_trial
    from showharness_drake.train import FtUnavailableError

    vlm = vlm_settings_from_args(args)

    def build(trial):
        return make_policy(args.policy, trial, tokens=args.tokens, vlm=vlm,
                           options=ft_options(args))
    try:
        policy = build(prepare_trial(scenario, task, args.condition, args.seed))
    except (UnknownPolicyError, UnknownPluginError, BackendError, FtUnavailableError) as e:
        raise ValueError(str(e)) from None
    if scenario.is_hardware and policy.privileged:
        raise ValueError(f"--policy {args.policy} reads the simulator's object poses; a hardware "
                         "rig has none (take a policy that looks at the cameras)")
    return build
