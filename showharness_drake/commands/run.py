"""`showharness run`: one episode on real robots (a hardware scenario)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from showharness_drake import interrupts
from showharness_drake.actions import ActionParseError
from showharness_drake.commands.common import (
    EXIT_NOTHING_MEASURED, add_ft_options, add_scenario_text_option, check_plugins_option,
    confirm_first_motion, ft_options, policy_names,
    progress_printer, say, steps_kept)
from showharness_drake.commands.vlm_flags import add_vlm_flags, vlm_settings_from_args
from showharness_drake.config_errors import ConfigError
from showharness_drake.durable import RecordingError, check_writable_folder


def add_parser(sub) -> None:
    ru = sub.add_parser("run", help="run one episode on real robots (a hardware scenario)",
                        description="The harness on the devices a hardware scenario names "
                                    "(docs/hardware.md). --dry-run connects, prints the state and "
                                    "writes one frame per camera, and moves nothing; otherwise the "
                                    "first motion waits for one confirmation (--yes skips it). "
                                    "Ctrl-C holds every arm and closes the episode folder (exit 130).")
    ru.add_argument("--scenario", required=True, help="a hardware scenario YAML (path or packaged name)")
    add_scenario_text_option(ru)
    ru.add_argument("--task", default="block_to_plate", help="the instruction the policy is given")
    ru.add_argument("--policy", default="scripted",
                    help="a registered policy that needs no simulator state: " + ", ".join(policy_names()))
    ru.add_argument("--tokens", nargs="+", help="units for --policy scripted, e.g. MV_UP GRASP")
    ru.add_argument("--seed", type=int, default=0, help="the seed of the policy's draws")
    ru.add_argument("--out", help="episode folder (default: runs/<task>_<policy>_<time>); with "
                                  "--dry-run, the folder for the frames")
    ru.add_argument("--dry-run", action="store_true", help="connect, print, one frame per camera; move nothing")
    ru.add_argument("--yes", action="store_true", help="start moving without the confirmation prompt")
    vlm = ru.add_argument_group("--policy vlm")
    add_vlm_flags(vlm, profile=True)
    add_ft_options(ru)
    ru.set_defaults(func=cmd_run)


def cmd_run(args) -> int:
    from showharness_drake.agent.backends.base import BackendError
    from showharness_drake.agent.plugins import UnknownPluginError
    from showharness_drake.data.recorder import EpisodeFolderTaken
    from showharness_drake.episode import END_INFRASTRUCTURE
    from showharness_drake.hardware_episode import (END_DRIVER_FAULT, ConfirmationDeclined,
                                                    HardwareEpisode)
    from showharness_drake.paths import resolve_scenario
    from showharness_drake.policy_registry import UnknownPolicyError, make_policy
    from showharness_drake.scenario import load_scenario
    from showharness_drake.station.hardware.drivers import DriverFault
    from showharness_drake.station.ports import PortContractError
    from showharness_drake.tasks.registry import UnknownTaskError, get_task
    from showharness_drake.tasks.trial import prepare_trial
    from showharness_drake.train import FtUnavailableError

    vlm = vlm_settings_from_args(args)
    try:
        if args.seed < 0:
            raise ValueError(f"--seed must be 0 or more, got {args.seed}")
        if args.tokens and args.policy != "scripted":
            raise ValueError(f"--tokens plays only with --policy scripted, not --policy {args.policy}")
        check_plugins_option(args)
        scenario_path = resolve_scenario(args.scenario)
        scenario = load_scenario(scenario_path, args.scenario_text)
        if not scenario.is_hardware:
            raise ValueError(f"--scenario {args.scenario}: a simulated scenario (it names no "
                             "drivers); run it with `showharness sim`")
        stamp = time.strftime('%Y%m%d-%H%M%S')
        if args.dry_run:   # the devices only: no task, no policy
            from showharness_drake.station.factory import make_station
            out = Path(args.out) if args.out else Path("runs") / f"dry_run_{stamp}"
            check_writable_folder(out, "--out")
            station = make_station(scenario)
        else:
            task = get_task(args.task)
            policy = make_policy(args.policy, prepare_trial(scenario, task, seed=args.seed),
                                 tokens=args.tokens, vlm=vlm, options=ft_options(args))
            out = Path(args.out) if args.out else Path("runs") / f"{task.name}_{policy.name}_{stamp}"
            check_writable_folder(out, "--out")
            if (out / "steps.jsonl").exists():
                raise ValueError(f"--out {out} already holds an episode; choose another --out")
            max_steps = task.step_cap(scenario.decision.max_steps)
            episode = HardwareEpisode(scenario, task, policy, out, scenario_path=str(scenario_path),
                                      seed=args.seed, progress=progress_printer(max_steps, scenario.arm_names))
    except (ConfigError, UnknownTaskError, UnknownPolicyError, ActionParseError,
            UnknownPluginError, BackendError, PortContractError, DriverFault, FtUnavailableError,
            ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.dry_run:
        return _dry_run(station, out)
    print(f"{task.name}: \"{task.instruction}\"  policy={policy.name} on {scenario_path} -> {out}",
          flush=True)
    try:
        result = episode.run(confirm=None if args.yes else confirm_first_motion)
    except ConfirmationDeclined as e:
        say(f"{e}")
        return 1
    except EpisodeFolderTaken as e:
        say(f"error: {e}")
        return 2
    except DriverFault as e:
        say(f"error: {e}; every arm was told to hold" + (
            f"; every executed step is in {out}" if out.exists() else ""))
        return 1
    except RecordingError as e:
        say(f"error: {e}; every arm holds, and {steps_kept(out)}")
        return 2
    except KeyboardInterrupt as e:
        kept = f"every executed step is in {out}" if out.exists() else "nothing was recorded"
        say(f"\ninterrupted ({str(e) or 'SIGINT'}); every arm holds; {kept}")
        return interrupts.exit_status(e)
    if result.reason == END_DRIVER_FAULT:
        say(f"error: {result.detail}; every arm was told to hold; the {result.steps} executed "
             f"steps are in {out}")
        return 1
    detail = f" ({result.detail})" if result.detail else ""
    print(f"reason={result.reason} steps={result.steps}{detail} wall={result.wall_time:.1f}s "
          f"out={out}", flush=True)
    if result.reason == END_INFRASTRUCTURE:
        say("error: the model server failed, so the episode measured nothing of the policy; "
            "every arm holds")
        return EXIT_NOTHING_MEASURED
    return 0 if result.reason == "done" else 1


def _dry_run(station, out: Path) -> int:
    """Connect, print every arm's state, write one frame per camera; move nothing."""
    import cv2

    from showharness_drake.hardware_episode import describe_state
    from showharness_drake.station.hardware.drivers import DriverFault

    try:
        station.connect()
        try:
            states, frames = station.readings()
            versions = station.versions()
        finally:
            station.close()
    except DriverFault as e:
        say(f"error: {e}")
        return 1
    print("port contract: ok (measured and command ports only; no privileged port)")
    for line in describe_state(states):
        print(line)
    out.mkdir(parents=True, exist_ok=True)
    for name, rgb in frames.items():
        path = out / f"{name}.png"
        cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        print(f"{name}: {rgb.shape[1]}x{rgb.shape[0]} frame -> {path}")
    for name, v in versions.items():
        print(f"{name}: " + " ".join(f"{k}={v[k]}" for k in v))
    print("dry run: nothing moved")
    return 0
