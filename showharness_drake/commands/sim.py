"""`showharness sim`: one episode in the Drake simulation."""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

from showharness_drake import interrupts
from showharness_drake.actions import ActionParseError
from showharness_drake.commands.common import (add_ft_options, add_lerobot_option,
                                               add_record_rate_option, add_scenario_option,
                                               lerobot_options, use_lerobot_python,
                                               add_scenario_text_option,
                                               add_stop_on_success_option, check_common_options,
                                               check_plugins_option,
                                               EXIT_NOTHING_MEASURED, ft_options,
                                               policy_names, progress_printer, say, steps_kept)
from showharness_drake.commands.vlm_flags import add_vlm_flags, vlm_settings_from_args
from showharness_drake.config_errors import ConfigError
from showharness_drake.durable import FolderError, RecordingError, check_writable_folder
from showharness_drake.protocol import from_stop_on_success


def add_parser(sub) -> None:
    sim = sub.add_parser("sim", help="run one episode in the Drake simulation")
    add_scenario_option(sim)
    add_scenario_text_option(sim)
    sim.add_argument("--task", default="block_to_plate", help="a task of the suites (docs/tasks.md)")
    sim.add_argument("--policy", default="oracle",
                     help="a registered policy: " + ", ".join(policy_names()))
    sim.add_argument("--tokens", nargs="+", help="units for --policy scripted, e.g. MV_DOWN@coarse GRASP")
    sim.add_argument("--seed", type=int, default=0,
                     help="the episode's seed: the objects' placement and the policy's draws")
    sim.add_argument("--out", help="episode folder (default: runs/<task>_<policy>_seed<N>_<time>)")
    sim.add_argument("--condition", default="default",
                     help="an environment variation (background, lighting, viewpoint, distractors, "
                          "shift_s1..s3) or interface condition (diagonal_moves, step_2cm)")
    sim.add_argument("--meshcat", action="store_true",
                     help="open Drake's Meshcat 3D view; it stays open after the episode until Ctrl-C")
    add_stop_on_success_option(sim)
    add_record_rate_option(sim)
    vlm = sim.add_argument_group("--policy vlm (zero-shot VLM agent)")
    add_vlm_flags(vlm, profile=True, replay=True)
    vlm.add_argument("--list-plugins", action="store_true", help="show the plugins and exit")
    add_ft_options(sim)
    cap = sim.add_argument_group("--policy cap (code as policy; the VLM flags choose its model)")
    cap.add_argument("--perception", choices=("privileged", "visual"),
                     help="locate() from the simulator's poses or from the VLM's pointing and "
                          "the camera's depth (default: privileged)")
    cap.add_argument("--turns", type=int, help="programs an episode at most (default: 3)")
    add_lerobot_option(sim.add_argument_group("--policy lerobot:PATH (a LeRobot-trained policy)"))
    sim.set_defaults(func=cmd_sim)


def cap_settings(args, vlm):
    """--policy cap's settings: the VLM flags plus --perception and --turns
    (None for another policy, which may not take them)."""
    given = {name: value for name, value in (("perception", args.perception), ("turns", args.turns))
             if value is not None}
    if args.policy != "cap":
        if given:
            raise ValueError(f"--{next(iter(given))} plays only with --policy cap, "
                             f"not --policy {args.policy}")
        return None
    from showharness_drake.agent.cap.policy import CapError
    from showharness_drake.agent.cap.settings import CapSettings, cap_options
    settings = CapSettings(**{f.name: getattr(vlm, f.name) for f in dataclasses.fields(vlm)}, **given)
    try:
        cap_options(settings)
    except CapError as e:
        raise ValueError(str(e)) from None
    return settings


def cmd_sim(args) -> int:
    from showharness_drake.data.recorder import EpisodeFolderTaken
    from showharness_drake.episode import END_INFRASTRUCTURE, run_episode, step_cap
    from showharness_drake.paths import resolve_scenario
    from showharness_drake.policy_registry import UnknownPolicyError, make_policy
    from showharness_drake.scenario import load_scenario
    from showharness_drake.station.parsing import StationBuildError
    from showharness_drake.eval.suites import check_condition
    from showharness_drake.tasks.registry import UnknownTaskError, get_task
    from showharness_drake.tasks.trial import prepare_trial

    from showharness_drake.agent.backends.base import BackendError
    from showharness_drake.agent.plugins import UnknownPluginError
    from showharness_drake.train import FtUnavailableError

    if args.list_plugins:      # the other options do not matter to the listing
        try:
            check_plugins_option(args)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        return list_plugins(args.plugins)
    vlm = vlm_settings_from_args(args)
    try:
        check_common_options(args)
        if args.tokens and args.policy != "scripted":
            raise ValueError(f"--tokens plays only with --policy scripted, not --policy {args.policy}")
        if args.replay and not Path(args.replay).is_dir():
            raise ValueError(f"--replay {args.replay}: no such cache folder")
        if args.out:
            check_writable_folder(args.out, "--out")
        scenario_path = resolve_scenario(args.scenario)
        scenario = load_scenario(scenario_path, args.scenario_text)
        if scenario.is_hardware:    # simulated anyway, it would look like a rehearsal of the rig
            raise ValueError(f"--scenario {args.scenario}: a hardware scenario (it names "
                             "drivers); run it with `showharness run`")
        task = get_task(args.task)
        check_condition(args.condition, task.name)
        trial = prepare_trial(scenario, task, args.condition, args.seed)
        use_lerobot_python(args)
        lerobot = lerobot_options(args)
        policy = make_policy("lerobot" if lerobot else args.policy, trial, tokens=args.tokens,
                             vlm=vlm, options=lerobot or cap_settings(args, vlm) or ft_options(args))
    except (ConfigError, UnknownTaskError, UnknownPolicyError, ActionParseError,
            UnknownPluginError, BackendError, FtUnavailableError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("runs") / (
        f"{task.name}_{policy.name}_seed{args.seed}_{time.strftime('%Y%m%d-%H%M%S')}")
    if (out / "steps.jsonl").exists():
        print(f"error: {out} already holds an episode; choose another --out", file=sys.stderr)
        return 2
    if not args.out:
        try:
            check_writable_folder(out, "--out")
        except FolderError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import StartMeshcat
        meshcat = StartMeshcat()
        print(f"meshcat: open {meshcat.web_url()} in a browser", flush=True)
    max_steps = step_cap(task, scenario, policy)
    condition = "" if args.condition == "default" else f" condition={args.condition}"
    print(f"{task.name}: \"{task.instruction}\"  policy={policy.name} seed={args.seed}{condition} "
          f"-> {out}", flush=True)
    try:
        result = run_episode(trial, policy, out, scenario_path=str(scenario_path),
                             meshcat=meshcat, progress=progress_printer(max_steps, scenario.arm_names),
                             protocol=from_stop_on_success(args.stop_on_success),
                             record_rate=args.record_rate)
    except (StationBuildError, EpisodeFolderTaken) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RecordingError as e:
        say(f"error: {e}; the episode stopped there, and {steps_kept(out)}")
        return 2
    except KeyboardInterrupt as e:
        kept = f"every executed step is in {out}" if out.exists() else "nothing was recorded"
        say(f"\ninterrupted ({str(e) or 'SIGINT'}); {kept}")
        return interrupts.exit_status(e)
    shortest = f" shortest={result.shortest_steps}" if result.shortest_steps is not None else ""
    stats = result.policy_stats or {}
    if stats.get("valid_answer_rate") is not None:
        usage = stats["usage"]
        cost = f" cost=${usage['cost_usd']:.4f}" if usage["cost_usd"] is not None else ""
        shortest += (f" valid_answers={100 * stats['valid_answer_rate']:.0f}% "
                     f"model_calls={usage['calls']} tokens={usage['total_tokens']}{cost}")
    detail = f" ({result.detail})" if result.detail else ""
    print(f"success={result.success} steps={result.steps}{shortest} reason={result.reason}{detail} "
          f"sim={result.sim_time:.1f}s wall={result.wall_time:.1f}s out={out}", flush=True)
    code = 0 if result.success else 1
    if result.reason == END_INFRASTRUCTURE:
        say("error: the model server failed, so the episode measured nothing of the policy")
        code = EXIT_NOTHING_MEASURED
    if meshcat is not None:
        _keep_viewer_open(meshcat)
    return code


def _keep_viewer_open(meshcat) -> None:
    """--meshcat: the 3D view stays up after the episode, to look at how it
    ended, until Ctrl-C (or another stop signal); the exit code stays the episode's."""
    import time
    print(f"meshcat: the view stays open at {meshcat.web_url()}; Ctrl-C to exit", flush=True)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass


def list_plugins(selection: str | None) -> int:
    from showharness_drake.agent.plugins import PLUGIN_CLASSES, parse_plugin_list
    enabled = parse_plugin_list(selection)
    for name, cls in PLUGIN_CLASSES.items():
        doc = " ".join((sys.modules[cls.__module__].__doc__ or "").split())
        summary = doc.split(": ", 1)[-1].split(". ")[0].rstrip(".")
        print(f"[{'x' if name in enabled else ' '}] {name:18s} {summary}")
    print("toggle with --plugins, e.g. --plugins=-action_chunking (leave one out), "
          "--plugins all, --plugins none,+proprioception")
    return 0
