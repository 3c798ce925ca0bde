"""`showharness analyze`: Drake's analysis tools on the controllers and the workspace."""

from __future__ import annotations

import sys
from pathlib import Path

from showharness_drake.config_errors import ConfigError
from showharness_drake.durable import FolderError, check_writable_folder
from showharness_drake.commands.common import add_scenario_text_option
from showharness_drake.paths import DEFAULT_SCENARIO_NAME


def add_parser(sub) -> None:
    from showharness_drake.analysis.run import add_arguments
    an = sub.add_parser("analyze", help="check the controllers and the workspace with Drake's "
                                        "analysis tools: verdicts, report.md/.json, plots",
                        description="Exit 0: every check passed; 1: a check failed; 2: bad input.")
    an.add_argument("--scenario", default=DEFAULT_SCENARIO_NAME, help="scenario YAML or name")
    add_scenario_text_option(an)
    an.add_argument("--arm", help="one arm of the scenario (default: every arm)")
    an.add_argument("--out", help="report folder (default: runs/analysis/<scenario>)")
    add_arguments(an)
    an.set_defaults(func=cmd_analyze)


def cmd_analyze(args) -> int:
    import dataclasses

    from showharness_drake.analysis.criteria import Criteria, flag
    from showharness_drake.analysis.report import write_report
    from showharness_drake.analysis.run import (CHECKS, AnalysisInputError, Options,
                                                parse_checks, run_checks, select_arms)
    from showharness_drake.paths import resolve_scenario
    from showharness_drake.scenario import load_scenario
    from showharness_drake.station.parsing import StationBuildError

    try:
        scenario = load_scenario(args.scenario, args.scenario_text)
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
        # Flushed: a log shows each stage as it starts and ends, not all at exit.
        show = lambda line: print(line, flush=True)
        results = run_checks(scenario, arms, checks, criteria, options, progress=show,
                             starting=show)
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
