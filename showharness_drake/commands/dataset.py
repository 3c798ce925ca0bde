"""`showharness dataset`: collect demonstrations, export and import datasets, stats."""

from __future__ import annotations

import sys
from pathlib import Path

from showharness_drake import interrupts
from showharness_drake.actions import ActionParseError
from showharness_drake.commands.common import (add_engine_options, add_record_rate_option,
                                               add_scenario_option, add_scenario_text_option,
                                               check_plugins_option, engine_from_args)
from showharness_drake.commands.vlm_flags import add_vlm_flags, vlm_settings_from_args


def add_parser(sub) -> None:
    ds = sub.add_parser("dataset", help="collect demonstrations, export and import datasets",
                        description="Episode folders are the one recorded format; LeRobot v3, "
                                    "sft JSONL and the original rollout layout are exports "
                                    "(see docs/datasets.md).")
    actions = ds.add_subparsers(dest="dataset_command", required=True)
    co = actions.add_parser("collect", help="record many episodes of one policy, in parallel, "
                                            "resumably (rerun the same command to resume)")
    co.add_argument("--task", action="append", help="repeatable (default: block_to_plate)")
    co.add_argument("--condition", action="append", help="repeatable (default: default)")
    co.add_argument("--policy", default="oracle",
                    help="oracle, oracle:fine (every move at the fine step), oracle:recover[=RATE] "
                         "(injected grasp failures, recovered), random, scripted:..., "
                         "vlm:<profile>")
    co.add_argument("--episodes", type=int, default=10, help="episodes per task and condition")
    co.add_argument("--workers", type=int, help="episodes at once (default: 1 local, the "
                                                "cluster's CPUs on Ray)")
    co.add_argument("--seed", type=int, default=0, help="base seed of the placements")
    co.add_argument("--out", required=True, help="dataset folder (an existing one is resumed)")
    add_scenario_option(co)
    add_scenario_text_option(co)
    co.add_argument("--keep-failed", action="store_true", help="keep the failed episodes too")
    co.add_argument("--until-done", action="store_true",
                    help="run each episode until the policy says DONE or the step cap, judged "
                         "after DONE's settle time, as eval does (default: stop at the first "
                         "success, the demonstration's end)")
    add_record_rate_option(co)
    add_vlm_flags(co.add_argument_group("vlm:<profile> policies"), profile=False)
    add_engine_options(co)
    ex = actions.add_parser("export", help="export episode folders to another format")
    ex.add_argument("source", help="a folder of episode folders (or one episode)")
    ex.add_argument("--format", required=True, choices=["lerobot", "sft", "showharness-rollouts"],
                    help="LeRobot v3.0, one sft JSONL row per decision, or the original "
                         "Show-Harness rollout layout (docs/datasets.md)")
    ex.add_argument("--out", required=True, help="a new folder (lerobot, rollouts) or *.jsonl (sft)")
    ex.add_argument("--only-success", action="store_true", help="only successful episodes")
    ex.add_argument("--fps", type=int, default=10, help="lerobot: frames per second of the videos")
    ex.add_argument("--action", choices=["unit", "ee_pose", "ee_delta", "joint"], default="unit",
                    help="lerobot: one frame per executed unit, its index as the action "
                         "(default), or continuous actions from the dense record at --rate: "
                         "the next measured tool pose, its change, or the next joint "
                         "positions, each with the finger width (docs/datasets.md)")
    ex.add_argument("--rate", type=int, metavar="HZ",
                    help="lerobot --action ee_pose|ee_delta|joint: control ticks per second "
                         "(default 10; the episodes' --record-rate must be at least this)")
    im = actions.add_parser("import", help="turn the original Show-Harness rollouts into episodes")
    im.add_argument("source", help="a folder of rollout_NNN folders (or one rollout)")
    im.add_argument("--from", dest="source_format", required=True, choices=["showharness-rollouts"],
                    help="the layout of SOURCE")
    im.add_argument("--out", required=True, help="a new folder for the episode folders")
    im.add_argument("--task", help="the task name to record (default: the rollout's metadata)")
    st = actions.add_parser("stats", help="episodes, successes, steps, units and sources")
    st.add_argument("source", help="a folder of episode folders (or one episode)")
    st.add_argument("--json", action="store_true", help="print the stats as one JSON object")
    ds.set_defaults(func=cmd_dataset)


def cmd_dataset(args) -> int:
    from showharness_drake.data.episodes import EpisodeError
    from showharness_drake.data.export import ExportError
    from showharness_drake.eval import EvalError, EvalRuntimeError

    try:
        return _DATASET_ACTIONS[args.dataset_command](args)
    except (EpisodeError, ExportError, EvalError, ActionParseError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except EvalRuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        print("\ninterrupted; nothing half-written was left (exports are moved into place "
              "at the end; collect resumes with the same command)", file=sys.stderr)
        return interrupts.exit_status(e)


def _dataset_collect(args) -> int:
    from showharness_drake.eval.collect import collect
    from showharness_drake.protocol import EpisodeProtocol

    if args.episodes < 1:
        print(f"error: --episodes must be at least 1, got {args.episodes}", file=sys.stderr)
        return 2
    try:
        check_plugins_option(args)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    vlm = vlm_settings_from_args(args)
    result = collect(args.task or ["block_to_plate"], args.condition or ["default"], args.policy,
                     args.episodes, args.seed, args.workers, Path(args.out),
                     scenario_path=args.scenario, scenario_text=args.scenario_text,
                     keep_failed=args.keep_failed, vlm_settings=vlm,
                     protocol=(EpisodeProtocol.UNTIL_DONE if args.until_done
                               else EpisodeProtocol.STOP_ON_SUCCESS),
                     engine=engine_from_args(args), record_rate=args.record_rate)
    rows = result.rows
    successes = sum(bool(r.get("success")) for r in rows)
    rate = rows.ran / rows.elapsed_s * 60 if rows.elapsed_s > 0 and rows.ran else 0.0
    print(f"{len(rows)} episodes ({rows.ran} run now, {rows.reused} earlier; {rate:.1f}/min), "
          f"{successes} successful; {result.kept} episode folders in {args.out}"
          + (f" ({result.removed} failed ones removed)" if result.removed else ""))
    return 0


def _dataset_export(args) -> int:
    from showharness_drake.data.export import select_episodes
    from showharness_drake.progress_bar import progress_bar, stage

    _check_export_options(args)
    # A stage that runs for a while says so (a quick one, or a refusal, stays
    # silent); writing counts its episodes.
    with stage(f"export: reading the episodes in {args.source} ..."):
        episodes = select_episodes(args.source, only_success=args.only_success)
    track = lambda items: progress_bar(items, desc=f"export {args.format} -> {args.out}",
                                       unit="episode")
    if args.format == "lerobot" and args.action != "unit":
        from showharness_drake.data.lerobot_continuous import export_lerobot_continuous
        counts = export_lerobot_continuous(episodes, args.out, args.action,
                                           rate=10 if args.rate is None else args.rate, track=track)
    elif args.format == "lerobot":
        from showharness_drake.data.lerobot import export_lerobot
        counts = export_lerobot(episodes, args.out, fps=args.fps, track=track)
    elif args.format == "sft":
        from showharness_drake.data.sft import export_sft
        counts = export_sft(episodes, args.out, root=args.source, track=track)
    else:
        from showharness_drake.data.rollouts import export_rollouts
        counts = export_rollouts(episodes, args.out, track=track)
    print(f"{args.format}: " + ", ".join(f"{v} {k}" for k, v in counts.items()) + f" -> {args.out}")
    for episode in episodes:
        if episode.truncated_tail:     # what a killed run leaves; exported, and marked
            print(f"note: {episode.path}/steps.jsonl ends in a half-written row (the run was "
                  f"killed mid-write); its {len(episode.steps)} whole steps were exported, "
                  "marked incomplete", file=sys.stderr)
        if args.action != "unit" and episode.dense_truncated:
            print(f"note: {episode.path}/dense.jsonl ends in a half-written row; its "
                  f"{len(episode.samples)} whole samples were exported, marked incomplete",
                  file=sys.stderr)
    return 0


def _check_export_options(args) -> None:
    from showharness_drake.data.export import ExportError
    if args.action != "unit" and args.format != "lerobot":
        raise ExportError(f"--action {args.action} is for --format lerobot")
    if args.rate is not None and args.action == "unit":
        raise ExportError("--rate is the continuous actions' tick rate (--action ee_pose|"
                          "ee_delta|joint); the per-unit export's frame rate is --fps")
    if args.rate is not None and args.rate < 1:
        raise ExportError(f"--rate must be at least 1 tick per second, got {args.rate}")


def _dataset_import(args) -> int:
    from showharness_drake.data.rollouts import import_rollouts
    counts = import_rollouts(args.source, args.out, task=args.task or "")
    print(f"imported {counts['episodes']} episodes ({counts['steps']} steps) -> {args.out}")
    return 0


def _dataset_stats(args) -> int:
    import json as json_module

    from showharness_drake.data.export import select_episodes
    from showharness_drake.data.stats import dataset_stats, format_stats
    stats = dataset_stats(select_episodes(args.source))
    print(json_module.dumps(stats, indent=2) if args.json else format_stats(stats))
    return 0


_DATASET_ACTIONS = {"collect": _dataset_collect, "export": _dataset_export,
                    "import": _dataset_import, "stats": _dataset_stats}
