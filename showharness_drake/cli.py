"""`showharness`: one entry point, subcommands.

    showharness sim --scenario diagrams/franka_sim.yaml --task block_to_plate \\
                    --policy oracle --seed 0 --out runs/demo [--meshcat]
    showharness sim --policy vlm --backend gemini --model gemini-3.1-pro-preview --effort medium
    showharness eval --suite cross_task --policy oracle --policy random --trials 10 --seed 0 \\
                     --workers 2 --out runs/eval_cross_task
    showharness train --data data/sim_block --model Qwen/Qwen3.5-2B --out runs/ft/qwen2b
    showharness sim --policy ft --model-path runs/ft/qwen2b --task banana_to_plate
    showharness analyze --scenario diagrams/piper_sim.yaml --checks stability,reach
    showharness run --scenario diagrams/franka_hardware.yaml --policy scripted --tokens MV_UP --dry-run
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from showharness_drake import interrupts
from showharness_drake.actions import ActionParseError
from showharness_drake.config_errors import ConfigError
from showharness_drake.data.durable import FolderError, RecordingError, check_writable_folder
from showharness_drake.paths import DEFAULT_SCENARIO_NAME


def _progress_printer(max_steps: int):
    def show(record) -> None:
        result = record.result
        status = result.status if result else "?"
        note = f"  ({result.reason})" if result and result.reason else ""
        late = "  TIMED OUT" if record.timed_out else ""
        print(f"step {record.step + 1:2d}/{max_steps}  {record.token:18s} "
              f"{record.step_size:6.3f}  {status:9s} settled in {record.settle_time:.2f}s "
              f"width {record.gripper_width_after:.3f}{late}{note}", flush=True)
    return show


def cmd_sim(args) -> int:
    from showharness_drake.data.recorder import EpisodeFolderTaken
    from showharness_drake.episode import run_episode
    from showharness_drake.paths import resolve_scenario
    from showharness_drake.policy_registry import UnknownPolicyError, make_policy
    from showharness_drake.scenario import load_scenario
    from showharness_drake.station.sim_station import StationBuildError
    from showharness_drake.eval.suites import check_condition
    from showharness_drake.tasks.spec import UnknownTaskError, get_task
    from showharness_drake.tasks.variations import with_interface

    from showharness_drake.agent.backends.base import BackendError
    from showharness_drake.agent.plugins import UnknownPluginError
    from showharness_drake.agent.vlm_settings import VlmSettings
    from showharness_drake.policy_registry import FtOptions
    from showharness_drake.train import FtUnavailableError

    if args.list_plugins:
        return list_plugins(args.plugins)
    vlm = VlmSettings(backend=args.backend, model=args.model, base_url=args.base_url,
                      plugins=args.plugins, effort=args.effort, cache=args.cache,
                      replay=args.replay, representation=args.representation,
                      rotation=args.rotation, demo_video=args.demo_video, arms=args.arms)
    try:
        _check_common_options(args)
        if args.tokens and args.policy != "scripted":
            raise ValueError(f"--tokens plays only with --policy scripted, not --policy {args.policy}")
        if args.replay and not Path(args.replay).is_dir():
            raise ValueError(f"--replay {args.replay}: no such cache folder")
        if args.out:
            check_writable_folder(args.out, "--out")
        scenario_path = resolve_scenario(args.scenario)
        scenario = load_scenario(scenario_path)
        task = get_task(args.task)
        check_condition(args.condition, task.name)
        policy = make_policy(args.policy, with_interface(scenario, args.condition), task,
                             args.seed, tokens=args.tokens, vlm=vlm,
                             options=(FtOptions(args.model_path, args.decoding)
                                      if args.policy == "ft" else None))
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
    max_steps = task.step_cap(scenario.decision.max_steps)
    condition = "" if args.condition == "default" else f" condition={args.condition}"
    print(f"{task.name}: \"{task.instruction}\"  policy={policy.name} seed={args.seed}{condition} "
          f"-> {out}", flush=True)
    try:
        result = run_episode(scenario, task, policy, args.seed, out, scenario_path=str(scenario_path),
                             meshcat=meshcat, progress=_progress_printer(max_steps),
                             condition=args.condition)
    except (StationBuildError, EpisodeFolderTaken) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RecordingError as e:
        _say(f"error: {e}; the episode stopped there, and every step before it is in {out}")
        return 2
    except KeyboardInterrupt as e:
        kept = f"every executed step is in {out}" if out.exists() else "nothing was recorded"
        _say(f"\ninterrupted ({str(e) or 'SIGINT'}); {kept}")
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
    return 0 if result.success else 1


def cmd_eval(args) -> int:
    import shlex

    from showharness_drake.eval import (EvalError, EvalRuntimeError, UnknownSuiteError, run_suite,
                                        suite_cells, summary, write_report)

    try:
        cells = suite_cells(args.suite)
    except UnknownSuiteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("runs") / (
        f"eval_{args.suite}_{time.strftime('%Y%m%d-%H%M%S')}")
    try:
        _check_common_options(args)
        check_writable_folder(out, "--out")
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from showharness_drake.agent.vlm_settings import VlmSettings
    vlm = VlmSettings(plugins=args.plugins, effort=args.effort, cache=args.cache,
                      representation=args.representation, rotation=args.rotation,
                      demo_video=args.demo_video, arms=args.arms)
    try:
        rows = run_suite(cells, args.policy or ["oracle"], trials=args.trials, seed=args.seed,
                         workers=args.workers, out=out, scenario_path=args.scenario,
                         vlm_settings=vlm, retry_errors=args.retry_errors)
    except (EvalError, EvalRuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2 if isinstance(e, EvalError) else 1
    except RecordingError as e:
        _say(f"error: {e}; every finished trial is kept in {out / 'results.jsonl'}; free the "
             "space and run the same command again to resume")
        return 2
    except KeyboardInterrupt as e:
        again = ["eval", "--suite", args.suite]
        for policy in args.policy or ["oracle"]:
            again += ["--policy", policy]
        again += ["--trials", str(args.trials), "--seed", str(args.seed), "--workers",
                  str(args.workers), "--out", str(out), "--scenario", str(args.scenario)]
        for flag in ("plugins", "effort", "cache", "demo_video"):
            if getattr(args, flag):
                again += [f"--{flag.replace('_', '-')}={getattr(args, flag)}"]
        if args.representation != "names_conventions":
            again += ["--representation", args.representation]
        if args.rotation:
            again += ["--rotation"]
        _say(f"resume with: showharness {shlex.join(again)}")
        return interrupts.exit_status(e)
    try:
        paths = write_report(rows, out)
    except KeyboardInterrupt as e:
        _say(f"\ninterrupted while writing the report; every trial is in {out / 'results.jsonl'}; "
             "run the same command again to write it")
        return interrupts.exit_status(e)
    except OSError as e:
        _say(f"error: could not write the report in {out}: {e.strerror or e}; every trial is in "
             f"{out / 'results.jsonl'}; run the same command again to write it")
        return 2
    print(summary(rows))
    print(f"results: {out / 'results.jsonl'}  table: {paths['summary.md']}  "
          f"plots: {paths['success_per_task.png']}, {paths['steps_per_task.png']}")
    return 0


# The flags of `showharness train`: each sets the TrainConfig field of the same name.
TRAIN_FLAGS = {"epochs": float, "max_steps": int, "learning_rate": float, "warmup_ratio": float,
               "weight_decay": float, "batch_size": int, "grad_accum": int, "lora_rank": int,
               "lora_alpha": int, "lora_dropout": float, "image_size": int, "history_length": int,
               "holdout_fraction": float, "save_steps": int, "keep_checkpoints": int, "seed": int,
               "device": str}


def cmd_train(args) -> int:
    from showharness_drake.train import FtUnavailableError, require_ft
    from showharness_drake.train.config import load_config

    try:
        require_ft()
        overrides = {name: getattr(args, name) for name in TRAIN_FLAGS}
        overrides.update(model=args.model, out=args.out, data=args.data,
                         bf16=False if args.no_bf16 else None,
                         successful_only=False if args.include_failed else None)
        config = load_config(args.config, overrides)
    except (ConfigError, FtUnavailableError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from showharness_drake.train.loop import TrainError, train
    from showharness_drake.train.merge import merge_adapter
    from showharness_drake.train.model import CheckpointError
    from showharness_drake.train.policy import FtModelError
    from showharness_drake.train.samples import DatasetError
    try:
        if args.merge_only:
            print(f"merged: {merge_adapter(config.out)}")
            return 0
        result = train(config, resume=args.resume)
        merged = merge_adapter(result.out) if args.merge else None
    except (DatasetError, CheckpointError, TrainError, FtModelError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ninterrupted; continue with the same command and --resume "
              f"(checkpoints in {Path(config.out) / 'checkpoints'})", file=sys.stderr)
        return 130
    accuracy = (f" held_out_token_accuracy={100 * result.held_out_token_accuracy:.1f}%"
                if result.held_out_token_accuracy is not None else "")
    print(f"trained {result.steps} steps on {result.samples} samples in {result.seconds:.0f}s"
          f"{accuracy} -> {result.out}" + (f" (merged: {merged})" if merged else ""))
    return 0


def cmd_analyze(args) -> int:
    import dataclasses

    from showharness_drake.analysis.criteria import Criteria, flag
    from showharness_drake.analysis.report import write_report
    from showharness_drake.analysis.run import (CHECKS, AnalysisInputError, Options,
                                                parse_checks, run_checks, select_arms)
    from showharness_drake.paths import resolve_scenario
    from showharness_drake.scenario import load_scenario
    from showharness_drake.station.sim_station import StationBuildError

    try:
        scenario = load_scenario(args.scenario)
        arms = select_arms(scenario, args.arm)
        checks = parse_checks(args.checks)
        # The scenario's criteria, each overridden by its flag where given.
        criteria = dataclasses.replace(scenario.analysis, **{
            f.name: getattr(args, f.name) for f in dataclasses.fields(Criteria)
            if getattr(args, f.name) is not None})
        criteria.validate(name=flag)
        options = Options(**{f.name: getattr(args, f.name) for f in dataclasses.fields(Options)})
        out = Path(args.out) if args.out else Path("runs") / "analysis" / resolve_scenario(
            args.scenario).stem
        check_writable_folder(out, "--out")
    except (ConfigError, AnalysisInputError, FolderError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        results = run_checks(scenario, arms, checks, criteria, options, progress=print)
    except StationBuildError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        paths = write_report(str(args.scenario), results, criteria, out,
                             [name for name in CHECKS if name not in checks])
    except OSError as e:
        print(f"error: could not write the report in {out}: {e.strerror or e}", file=sys.stderr)
        return 2
    print(f"report: {paths['report.md']}  numbers: {paths['report.json']}")
    return 0 if all(r.passed for r in results) else 1


def _check_common_options(args) -> None:
    """What `sim` and `eval` both refuse before anything runs (ValueError)."""
    if args.seed < 0:
        raise ValueError(f"--seed must be 0 or more, got {args.seed}")
    if args.cache:
        check_writable_folder(args.cache, "--cache")


def _say(line: str) -> None:
    """Print to stderr, even after SIGHUP took the terminal away."""
    try:
        print(line, file=sys.stderr, flush=True)
    except OSError:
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


def _add_vlm_options(group) -> None:
    """The harness options a VLM policy takes, in `sim` and in `eval`."""
    group.add_argument("--plugins", help="'default', 'all', 'none', a list, or edits like "
                                         "-action_chunking,+visual_prompt (write --plugins=-name)")
    group.add_argument("--effort", choices=["low", "medium", "high"], help="thinking effort")
    group.add_argument("--cache", help="cache model responses in this directory")
    group.add_argument("--representation", default="names_conventions",
                       choices=["names_conventions", "names_only", "symbols_conventions",
                                "symbols_only"], help="how the action alphabet is shown")
    group.add_argument("--rotation", action="store_true",
                       help="offer ROTATE_CW / ROTATE_CCW (tasks that need them always do)")
    group.add_argument("--demo-video", help="a demonstration video the planner learns the procedure from")
    group.add_argument("--arms", choices=["joint", "independent"], default="joint",
                       help="two-arm rigs: one model call naming a unit per arm (joint, the paper's), "
                            "or one single-arm agent per arm (independent)")


def _policy_names() -> list[str]:
    from showharness_drake.policy_registry import policy_names
    return policy_names()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="showharness", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("sim", help="run one episode in the Drake simulation")
    sim.add_argument("--scenario", default=DEFAULT_SCENARIO_NAME,
                     help="a scenario YAML path, or the name of a packaged one (franka_sim)")
    sim.add_argument("--task", default="block_to_plate")
    sim.add_argument("--policy", default="oracle",
                     help="a registered policy: " + ", ".join(_policy_names()))
    sim.add_argument("--tokens", nargs="+", help="units for --policy scripted, e.g. MV_DOWN@coarse GRASP")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--out", help="episode folder (default: runs/<task>_<policy>_seed<N>_<time>)")
    sim.add_argument("--condition", default="default",
                     help="an environment variation (background, lighting, viewpoint, distractors, "
                          "shift_s1..s3) or interface condition (diagonal_moves)")
    sim.add_argument("--meshcat", action="store_true", help="open Drake's Meshcat 3D view")
    vlm = sim.add_argument_group("--policy vlm (zero-shot VLM agent)")
    vlm.add_argument("--backend", default="openai",
                     help="a packaged provider profile (diagrams/backends/: openai, vllm, sglang, "
                          "ollama, openrouter, gemini, gemini_openai, anthropic) or a YAML path")
    vlm.add_argument("--model", help="override the profile's model")
    vlm.add_argument("--base-url", help="override the profile's base URL")
    _add_vlm_options(vlm)
    vlm.add_argument("--list-plugins", action="store_true", help="show the plugins and exit")
    vlm.add_argument("--replay", help="replay an episode from this cache with no network calls")
    ft = sim.add_argument_group("--policy ft (a VLM fine-tuned with showharness train)")
    ft.add_argument("--model-path", help="the --out folder of `showharness train` (or its merged/)")
    ft.add_argument("--decoding", choices=["score", "trie"], default="score",
                    help="score every allowed unit exactly, or decode greedily within their prefix trie")
    sim.set_defaults(func=cmd_sim)

    ev = sub.add_parser("eval", help="evaluate policies over a task suite: results, table, plots",
                        description="Run every (policy, task, condition, trial) of a suite as a "
                                    "recorded episode, resumably, and write summary.md/.csv and "
                                    "plots. Rerun the same command to resume an interrupted run.")
    ev.add_argument("--suite", default="cross_task", help="a suite name (cross_task, smoke, ...)")
    ev.add_argument("--policy", action="append",
                    help="repeatable: oracle, random, scripted:TOKEN,TOKEN, vlm:<backend profile> or "
                         "vlm-independent:<backend profile> "
                         "(default: oracle)")
    ev.add_argument("--trials", type=int, default=10, help="trials per task and policy")
    ev.add_argument("--seed", type=int, default=0, help="base seed of the trial placements")
    ev.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    ev.add_argument("--out", help="run folder (default: runs/eval_<suite>_<time>); "
                                  "an existing one is resumed")
    ev.add_argument("--scenario", default=DEFAULT_SCENARIO_NAME,
                    help="a scenario YAML path, or the name of a packaged one (franka_sim)")
    ev.add_argument("--retry-errors", action="store_true",
                    help="when resuming, run again the trials that raised (error rows)")
    _add_vlm_options(ev.add_argument_group("vlm:<profile> policies (all of them in this run)"))
    ev.set_defaults(func=cmd_eval)
    _add_gumi_parser(sub)
    _add_run_parser(sub)
    _add_dataset_parser(sub)
    _add_train_parser(sub)

    from showharness_drake.analysis.run import add_arguments
    an = sub.add_parser("analyze", help="check the controllers and the workspace with Drake's "
                                        "analysis tools: verdicts, report.md/.json, plots",
                        description="Exit 0: every check passed; 1: a check failed; 2: bad input.")
    an.add_argument("--scenario", default=DEFAULT_SCENARIO_NAME, help="scenario YAML or name")
    an.add_argument("--arm", help="one arm of the scenario (default: every arm)")
    an.add_argument("--out", help="report folder (default: runs/analysis/<scenario>)")
    add_arguments(an)
    an.set_defaults(func=cmd_analyze)
    return parser


def _add_train_parser(sub) -> None:
    tr = sub.add_parser("train", help="LoRA-train a small VLM on demonstrations (the ft policy)",
                        description="Fine-tune a Qwen3.5 VLM to predict one unit per decision "
                                    "from P_min (defaults: the paper's recipe). Needs .[ft].")
    tr.add_argument("--data", action="append",
                    help="repeatable: an episode folder tree or an sft JSONL export")
    tr.add_argument("--model", help="base checkpoint: a local folder or a hub id already in the "
                                    "local cache (default Qwen/Qwen3.5-2B)")
    tr.add_argument("--out", help="run folder (default runs/ft/run)")
    tr.add_argument("--config", help="a YAML training config (fields of train/config.py); flags win")
    tr.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out")
    tr.add_argument("--merge", action="store_true", help="also write OUT/merged: adapter folded in")
    tr.add_argument("--merge-only", action="store_true", help="merge the finished run in --out, no training")
    tr.add_argument("--no-bf16", action="store_true", help="train in float32 on a GPU too")
    tr.add_argument("--include-failed", action="store_true", help="also train on failed episodes")
    for name, kind in TRAIN_FLAGS.items():
        tr.add_argument(f"--{name.replace('_', '-')}", type=kind, dest=name)
    tr.set_defaults(func=cmd_train)


# -- run (a hardware scenario) ----------------------------------------------------------

def cmd_run(args) -> int:
    from showharness_drake.agent.backends.base import BackendError
    from showharness_drake.agent.plugins import UnknownPluginError
    from showharness_drake.agent.vlm_settings import VlmSettings
    from showharness_drake.data.recorder import EpisodeFolderTaken
    from showharness_drake.hardware_episode import (END_DRIVER_FAULT, ConfirmationDeclined,
                                                    HardwareEpisode)
    from showharness_drake.paths import resolve_scenario
    from showharness_drake.policy_registry import UnknownPolicyError, make_policy
    from showharness_drake.scenario import load_scenario
    from showharness_drake.station.hardware.drivers import DriverFault
    from showharness_drake.station.ports import PortContractError
    from showharness_drake.tasks.spec import UnknownTaskError, get_task

    vlm = VlmSettings(backend=args.backend, model=args.model, base_url=args.base_url,
                      plugins=args.plugins, effort=args.effort, cache=args.cache,
                      representation=args.representation, rotation=args.rotation,
                      demo_video=args.demo_video, arms=args.arms)
    try:
        if args.seed < 0:
            raise ValueError(f"--seed must be 0 or more, got {args.seed}")
        if args.tokens and args.policy != "scripted":
            raise ValueError(f"--tokens plays only with --policy scripted, not --policy {args.policy}")
        scenario_path = resolve_scenario(args.scenario)
        scenario = load_scenario(scenario_path)
        if not scenario.is_hardware:
            raise ValueError(f"--scenario {args.scenario}: a simulated scenario (it names no "
                             "drivers); run it with `showharness sim`")
        task = get_task(args.task)
        policy = make_policy(args.policy, scenario, task, args.seed, tokens=args.tokens, vlm=vlm)
        stamp = time.strftime('%Y%m%d-%H%M%S')
        out = Path(args.out) if args.out else Path("runs") / (
            f"{'dry_run' if args.dry_run else task.name + '_' + policy.name}_{stamp}")
        check_writable_folder(out, "--out")
        if not args.dry_run and (out / "steps.jsonl").exists():
            raise ValueError(f"--out {out} already holds an episode; choose another --out")
        max_steps = task.step_cap(scenario.decision.max_steps)
        episode = HardwareEpisode(scenario, task, policy, None if args.dry_run else out,
                                  scenario_path=str(scenario_path), seed=args.seed,
                                  progress=_progress_printer(max_steps))
    except (ConfigError, UnknownTaskError, UnknownPolicyError, ActionParseError,
            UnknownPluginError, BackendError, PortContractError, DriverFault, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.dry_run:
        return _dry_run(episode.station, out)
    print(f"{task.name}: \"{task.instruction}\"  policy={policy.name} on {scenario_path} -> {out}",
          flush=True)
    try:
        result = episode.run(confirm=None if args.yes else _confirm_first_motion)
    except ConfirmationDeclined as e:
        _say(f"{e}")
        return 1
    except EpisodeFolderTaken as e:
        _say(f"error: {e}")
        return 2
    except DriverFault as e:
        _say(f"error: {e}; every arm was told to hold" + (
            f"; every executed step is in {out}" if out.exists() else ""))
        return 1
    except RecordingError as e:
        _say(f"error: {e}; every arm holds, and every step before it is in {out}")
        return 2
    except KeyboardInterrupt as e:
        kept = f"every executed step is in {out}" if out.exists() else "nothing was recorded"
        _say(f"\ninterrupted ({str(e) or 'SIGINT'}); every arm holds; {kept}")
        return interrupts.exit_status(e)
    if result.reason == END_DRIVER_FAULT:
        _say(f"error: {result.detail}; every arm was told to hold; the {result.steps} executed "
             f"steps are in {out}")
        return 1
    detail = f" ({result.detail})" if result.detail else ""
    print(f"reason={result.reason} steps={result.steps}{detail} wall={result.wall_time:.1f}s "
          f"out={out}", flush=True)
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
        _say(f"error: {e}")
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


def _confirm_first_motion(states) -> bool:
    """Show where the arms are and ask once before anything moves."""
    from showharness_drake.hardware_episode import describe_state

    for line in describe_state(states):
        print(line, flush=True)
    try:
        answer = input("The arms will move. Is the workspace clear and the stop button at hand? "
                       "Type 'yes' to start: ")
    except EOFError:
        return False
    return answer.strip().lower() in ("y", "yes")


def _add_run_parser(sub) -> None:
    ru = sub.add_parser("run", help="run one episode on real robots (a hardware scenario)",
                        description="The harness on the devices a hardware scenario names "
                                    "(docs/hardware.md). --dry-run connects, prints the state and "
                                    "writes one frame per camera, and moves nothing; otherwise the "
                                    "first motion waits for one confirmation (--yes skips it). "
                                    "Ctrl-C holds every arm and closes the episode folder (exit 130).")
    ru.add_argument("--scenario", required=True, help="a hardware scenario YAML (path or packaged name)")
    ru.add_argument("--task", default="block_to_plate", help="the instruction the policy is given")
    ru.add_argument("--policy", default="scripted",
                    help="a registered policy that needs no simulator state: " + ", ".join(_policy_names()))
    ru.add_argument("--tokens", nargs="+", help="units for --policy scripted, e.g. MV_UP GRASP")
    ru.add_argument("--seed", type=int, default=0)
    ru.add_argument("--out", help="episode folder (default: runs/<task>_<policy>_<time>); with "
                                  "--dry-run, the folder for the frames")
    ru.add_argument("--dry-run", action="store_true", help="connect, print, one frame per camera; move nothing")
    ru.add_argument("--yes", action="store_true", help="start moving without the confirmation prompt")
    vlm = ru.add_argument_group("--policy vlm")
    vlm.add_argument("--backend", default="openai", help="a provider profile, as in sim")
    vlm.add_argument("--model", help="override the profile's model")
    vlm.add_argument("--base-url", help="override the profile's base URL")
    _add_vlm_options(vlm)
    ru.set_defaults(func=cmd_run)


# -- gumi -------------------------------------------------------------------------------

def cmd_gumi(args) -> int:
    import secrets

    from showharness_drake.eval.suites import check_condition
    from showharness_drake.paths import resolve_scenario
    from showharness_drake.scenario import load_scenario
    from showharness_drake.station.sim_station import StationBuildError
    from showharness_drake.tasks.spec import UnknownTaskError, get_task

    try:
        from showharness_drake.gumi.controller import GumiController
        from showharness_drake.gumi.server import is_loopback, serve
    except ImportError as e:
        print(f'error: gumi needs FastAPI and uvicorn ({e}); pip install -e ".[gumi]"',
              file=sys.stderr)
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
        scenario_path = resolve_scenario(args.scenario)
        scenario = load_scenario(scenario_path)
        if scenario.is_hardware:
            raise ValueError(f"--scenario {args.scenario}: GUMI on a hardware scenario is not "
                             "supported yet (it drives the simulation); use `showharness run`")
        task = get_task(args.task)
        check_condition(args.condition, task.name)
        make_policy = _gumi_policy_factory(args, scenario, task)
        controller = GumiController(scenario, task, Path(args.out), seed=args.seed,
                                    scenario_path=str(scenario_path), condition=args.condition,
                                    make_inner_policy=make_policy, rate=args.rate)
        controller.start()
    except (ConfigError, UnknownTaskError, ActionParseError, StationBuildError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        serve(controller, args.host, args.port, token,
              on_ready=lambda url: print(f"GUMI: open {url}  (episodes -> {args.out}; "
                                         "Ctrl-C to stop)", flush=True))
    except OSError as e:
        print(f"error: --host {args.host} --port {args.port}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        pass                         # uvicorn shut down cleanly first, then re-raised Ctrl-C
    finally:
        controller.stop()
    print("GUMI stopped; the open episode folder was closed", flush=True)
    return 0


def _gumi_policy_factory(args, scenario, task):
    """None (a person drives) or seed -> the policy the person watches; built
    once now so that a bad policy or backend fails before the page opens."""
    if args.policy == "human":
        return None
    from showharness_drake.agent.backends.base import BackendError
    from showharness_drake.agent.plugins import UnknownPluginError
    from showharness_drake.agent.vlm_settings import VlmSettings
    from showharness_drake.policy_registry import UnknownPolicyError, make_policy
    from showharness_drake.tasks.variations import with_interface

    vlm = VlmSettings(backend=args.backend, model=args.model, base_url=args.base_url,
                      plugins=args.plugins, effort=args.effort, cache=args.cache)
    scenario = with_interface(scenario, args.condition)

    def build(seed: int):
        return make_policy(args.policy, scenario, task, seed, tokens=args.tokens, vlm=vlm)
    try:
        build(args.seed)
    except (UnknownPolicyError, UnknownPluginError, BackendError) as e:
        raise ValueError(str(e)) from None
    return build


def _add_gumi_parser(sub) -> None:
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
    gu.add_argument("--scenario", default=DEFAULT_SCENARIO_NAME,
                    help="a scenario YAML path, or the name of a packaged one (franka_sim)")
    gu.add_argument("--task", default="block_to_plate")
    gu.add_argument("--seed", type=int, default=0, help="the first episode's seed")
    gu.add_argument("--condition", default="default", help="an environment condition, as in sim")
    gu.add_argument("--out", default="runs/gumi", help="folder for the episode folders")
    gu.add_argument("--host", default="127.0.0.1",
                    help="address to bind (anything but loopback requires a token)")
    gu.add_argument("--port", type=int, default=8765, help="port (0: any free one)")
    gu.add_argument("--token", help="the token every request must carry (generated off loopback)")
    gu.add_argument("--rate", type=float, default=1.0,
                    help="simulated seconds per wall second while units execute")
    gu.add_argument("--policy", default="human",
                    help="human (default), or a policy of the registry to watch and take over: oracle, vlm, "
                         "random, scripted, ...")
    gu.add_argument("--tokens", nargs="+", help="units for --policy scripted")
    vlm = gu.add_argument_group("--policy vlm")
    vlm.add_argument("--backend", default="openai", help="provider profile, as in sim")
    vlm.add_argument("--model")
    vlm.add_argument("--base-url")
    vlm.add_argument("--plugins")
    vlm.add_argument("--effort", choices=["low", "medium", "high"])
    vlm.add_argument("--cache", help="cache model responses in this directory")
    gu.set_defaults(func=cmd_gumi)


# -- dataset ----------------------------------------------------------------------------

def cmd_dataset(args) -> int:
    from showharness_drake.data.episodes import NotAnEpisodeError
    from showharness_drake.data.export import ExportError
    from showharness_drake.eval import EvalError, EvalRuntimeError

    try:
        return _DATASET_ACTIONS[args.dataset_command](args)
    except (NotAnEpisodeError, ExportError, EvalError, ActionParseError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except EvalRuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\ninterrupted; nothing half-written was left (exports are moved into place "
              "at the end; collect resumes with the same command)", file=sys.stderr)
        return 130


def _dataset_collect(args) -> int:
    from showharness_drake.agent.vlm_settings import VlmSettings
    from showharness_drake.data.collect import collect

    if args.episodes < 1:
        print(f"error: --episodes must be at least 1, got {args.episodes}", file=sys.stderr)
        return 2
    vlm = VlmSettings(plugins=args.plugins, effort=args.effort, cache=args.cache)
    result = collect(args.task or ["block_to_plate"], args.condition or ["default"], args.policy,
                     args.episodes, args.seed, args.workers, Path(args.out),
                     scenario_path=args.scenario, keep_failed=args.keep_failed, vlm_settings=vlm)
    rows = result.rows
    successes = sum(bool(r.get("success")) for r in rows)
    rate = rows.ran / rows.elapsed_s * 60 if rows.elapsed_s > 0 and rows.ran else 0.0
    print(f"{len(rows)} episodes ({rows.ran} run now, {rows.reused} earlier; {rate:.1f}/min), "
          f"{successes} successful; {result.kept} episode folders in {args.out}"
          + (f" ({result.removed} failed ones removed)" if result.removed else ""))
    return 0


def _dataset_export(args) -> int:
    from showharness_drake.data.export import select_episodes

    episodes = select_episodes(args.source, only_success=args.only_success)
    if args.format == "lerobot":
        from showharness_drake.data.lerobot import export_lerobot
        counts = export_lerobot(episodes, args.out, fps=args.fps)
    elif args.format == "sft":
        from showharness_drake.data.sft import export_sft
        counts = export_sft(episodes, args.out, root=args.source)
    else:
        from showharness_drake.data.rollouts import export_rollouts
        counts = export_rollouts(episodes, args.out)
    print(f"{args.format}: " + ", ".join(f"{v} {k}" for k, v in counts.items()) + f" -> {args.out}")
    return 0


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


def _add_dataset_parser(sub) -> None:
    ds = sub.add_parser("dataset", help="collect demonstrations, export and import datasets",
                        description="Episode folders are the one recorded format; LeRobot v3, "
                                    "sft JSONL and the original rollout layout are exports "
                                    "(see docs/datasets.md).")
    actions = ds.add_subparsers(dest="dataset_command", required=True)
    co = actions.add_parser("collect", help="record many episodes of one policy, in parallel, "
                                            "resumably (rerun the same command to resume)")
    co.add_argument("--task", action="append", help="repeatable (default: block_to_plate)")
    co.add_argument("--condition", action="append", help="repeatable (default: default)")
    co.add_argument("--policy", default="oracle", help="oracle, random, scripted:..., vlm:<profile>")
    co.add_argument("--episodes", type=int, default=10, help="episodes per task and condition")
    co.add_argument("--workers", type=int, default=1)
    co.add_argument("--seed", type=int, default=0, help="base seed of the placements")
    co.add_argument("--out", required=True, help="dataset folder (an existing one is resumed)")
    co.add_argument("--scenario", default=DEFAULT_SCENARIO_NAME,
                    help="a scenario YAML path, or the name of a packaged one (franka_sim)")
    co.add_argument("--keep-failed", action="store_true", help="keep the failed episodes too")
    co.add_argument("--plugins", help="for vlm policies, as in eval")
    co.add_argument("--effort", choices=["low", "medium", "high"])
    co.add_argument("--cache", help="cache model responses in this directory")
    ex = actions.add_parser("export", help="export episode folders to another format")
    ex.add_argument("source", help="a folder of episode folders (or one episode)")
    ex.add_argument("--format", required=True, choices=["lerobot", "sft", "showharness-rollouts"])
    ex.add_argument("--out", required=True, help="a new folder (lerobot, rollouts) or *.jsonl (sft)")
    ex.add_argument("--only-success", action="store_true", help="only successful episodes")
    ex.add_argument("--fps", type=int, default=10, help="lerobot: frames per second of the videos")
    im = actions.add_parser("import", help="turn the original Show-Harness rollouts into episodes")
    im.add_argument("source", help="a folder of rollout_NNN folders (or one rollout)")
    im.add_argument("--from", dest="source_format", required=True, choices=["showharness-rollouts"])
    im.add_argument("--out", required=True, help="a new folder for the episode folders")
    im.add_argument("--task", help="the task name to record (default: the rollout's metadata)")
    st = actions.add_parser("stats", help="episodes, successes, steps, units and sources")
    st.add_argument("source")
    st.add_argument("--json", action="store_true")
    ds.set_defaults(func=cmd_dataset)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    # SIGTERM and SIGHUP take Ctrl-C's path: the same cleanup, exit 128 + signal.
    with interrupts.stop_signals_interrupt():
        try:
            return args.func(args)
        except KeyboardInterrupt as e:  # before a run started: nothing to clean up
            _say(f"\ninterrupted ({str(e) or 'SIGINT'}) before anything ran")
            return interrupts.exit_status(e)


if __name__ == "__main__":
    sys.exit(main())
