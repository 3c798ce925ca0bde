"""`showharness eval`: policies over a task suite, resumably; results, table, plots."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from showharness_drake import interrupts
from showharness_drake.commands.common import (add_engine_options, add_lerobot_option,
                                               add_record_rate_option, add_scenario_option,
                                               use_lerobot_python,
                                               add_scenario_text_option,
                                               add_stop_on_success_option, check_common_options,
                                               EXIT_NOTHING_MEASURED, engine_flags,
                                               engine_from_args, say)
from showharness_drake.commands.vlm_flags import (add_vlm_flags, vlm_flags_typed,
                                                  vlm_settings_from_args)
from showharness_drake.durable import RecordingError, check_writable_folder
from showharness_drake.protocol import from_stop_on_success, protocol_flag


def add_parser(sub) -> None:
    ev = sub.add_parser("eval", help="evaluate policies over a task suite: results, table, plots",
                        description="Run every (policy, task, condition, trial) of a suite as a "
                                    "recorded episode, resumably, and write summary.md/.csv and "
                                    "plots. Rerun the same command to resume an interrupted run.")
    ev.add_argument("--suite", default="cross_task", help="a suite name (cross_task, smoke, ...)")
    ev.add_argument("--policy", action="append",
                    help="repeatable: oracle, random, scripted:TOKEN,TOKEN, vlm:<backend profile>, "
                         "vlm-independent:<backend profile>, cap:<backend profile>[,turns=N], "
                         "ft:<run folder>[,planner=<backend profile>] "
                         "or lerobot:CHECKPOINT[,space=ee_delta,fps=N,...] (default: oracle)")
    ev.add_argument("--trials", type=int, default=10, help="trials per task and policy")
    ev.add_argument("--seed", type=int, default=0, help="base seed of the trial placements")
    ev.add_argument("--workers", type=int, help="trials at once: worker processes (default 1) "
                                                "or Ray tasks (default: the cluster's CPUs)")
    ev.add_argument("--out", help="run folder (default: runs/eval_<suite>_<time>); "
                                  "an existing one is resumed")
    add_scenario_option(ev)
    add_scenario_text_option(ev)
    add_stop_on_success_option(ev)
    add_record_rate_option(ev)
    ev.add_argument("--retry-errors", action="store_true",
                    help="when resuming, run again the trials that raised (error rows)")
    add_vlm_flags(ev.add_argument_group("vlm:<profile> policies (all of them in this run)"),
                  profile=False)
    add_engine_options(ev)
    add_lerobot_option(ev)
    ev.set_defaults(func=cmd_eval)


def cmd_eval(args) -> int:
    import shlex

    from showharness_drake.eval import (EvalError, EvalRuntimeError, UnknownSuiteError, run_suite,
                                        suite_cells, summary, tabulate, write_report)

    try:
        cells = suite_cells(args.suite)
    except UnknownSuiteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("runs") / (
        f"eval_{args.suite}_{time.strftime('%Y%m%d-%H%M%S')}")
    try:
        check_common_options(args)
        check_writable_folder(out, "--out")
        use_lerobot_python(args)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    vlm = vlm_settings_from_args(args)
    try:
        rows = run_suite(cells, args.policy or ["oracle"], trials=args.trials, seed=args.seed,
                         workers=args.workers, out=out, scenario_path=args.scenario,
                         scenario_text=args.scenario_text,
                         protocol=from_stop_on_success(args.stop_on_success),
                         record_rate=args.record_rate, vlm_settings=vlm, retry_errors=args.retry_errors, engine=engine_from_args(args))
    except (EvalError, EvalRuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2 if isinstance(e, EvalError) else 1
    except RecordingError as e:
        say(f"error: {e}; every finished trial is kept in {out / 'results.jsonl'}; free the "
             "space and run the same command again to resume")
        return 2
    except KeyboardInterrupt as e:
        say(f"resume with: showharness {shlex.join(resume_command(args, out))}")
        return interrupts.exit_status(e)
    try:
        paths = write_report(rows, out)
    except KeyboardInterrupt as e:
        say(f"\ninterrupted while writing the report; every trial is in {out / 'results.jsonl'}; "
             "run the same command again to write it")
        return interrupts.exit_status(e)
    except OSError as e:
        say(f"error: could not write the report in {out}: {e.strerror or e}; every trial is in "
             f"{out / 'results.jsonl'}; run the same command again to write it")
        return 2
    print(summary(rows))
    print(f"results: {out / 'results.jsonl'}  table: {paths['summary.md']}  "
          f"plots: {paths['success_per_task.png']}, {paths['steps_per_task.png']}")
    unmeasured = [p for p, t in tabulate(rows).total.items() if t.errors and not t.trials]
    if unmeasured:
        say(f"error: every trial of {', '.join(unmeasured)} ended in an error, so nothing of it "
            "was measured; fix the cause and rerun the same command with --retry-errors")
        return EXIT_NOTHING_MEASURED
    return 0


def resume_command(args, out: Path) -> list[str]:
    """The arguments that resume this run: the same cells, trials, engine and VLM flags."""
    again = ["eval", "--suite", args.suite]
    for policy in args.policy or ["oracle"]:
        again += ["--policy", policy]
    again += ["--trials", str(args.trials), "--seed", str(args.seed)]
    if args.workers is not None:
        again += ["--workers", str(args.workers)]
    again += ["--out", str(out), "--scenario", str(args.scenario), *engine_flags(args)]
    if args.scenario_text:
        again += ["--scenario-text", args.scenario_text]
    again += protocol_flag(from_stop_on_success(args.stop_on_success))
    if args.lerobot_python:
        again += ["--lerobot-python", args.lerobot_python]
    return again + vlm_flags_typed(args)
