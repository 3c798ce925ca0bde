"""`showharness`: one entry point, subcommands.

    showharness sim --scenario diagrams/franka_sim.yaml --task block_to_plate \\
                    --policy oracle --seed 0 --out runs/demo [--meshcat]
    showharness sim --policy vlm --backend gemini --model gemini-3.1-pro-preview --effort medium
    showharness view runs/demo
    showharness eval --suite cross_task --policy oracle --policy random --trials 10 --seed 0 \\
                     --workers 2 --out runs/eval_cross_task
    showharness train --data data/sim_block --model Qwen/Qwen3.5-2B --out runs/ft/qwen2b
    showharness sim --policy ft --model-path runs/ft/qwen2b --task banana_to_plate
    showharness analyze --scenario diagrams/piper_sim.yaml --checks stability,reach
    showharness run --scenario diagrams/franka_hardware.yaml --policy scripted --tokens MV_UP --dry-run
    showharness double piper --rig     # a simulated rig to rehearse `run` on (docs/hardware.md)
"""

from __future__ import annotations

import argparse
import sys

from showharness_drake import interrupts
from showharness_drake.commands import analyze, dataset, double, gumi, run, sim, train, view
from showharness_drake.commands import eval as eval_suite  # the module name is the subcommand's
from showharness_drake.commands.common import say
from showharness_drake.commands.help_format import show_defaults


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("showharness-drake")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


RIG_COMMANDS = ("gumi", "run")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="showharness", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    # The order here is the order `showharness --help` lists them in.
    for command in (sim, eval_suite, view, gumi, run, double, dataset, train, analyze):
        command.add_parser(sub)
    show_defaults(parser)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    # SIGTERM and SIGHUP take Ctrl-C's path: the same cleanup, exit 128 + signal.
    # A command that may drive a rig has no hard exit: its arms must be told
    # to hold and its devices closed, however many signals come.
    # Run from the command line (no argv), the process exits right after:
    # a late signal must not turn its chosen status into a traceback.
    with interrupts.stop_signals_interrupt(hard_exit=args.command not in RIG_COMMANDS,
                                           then_ignore=argv is None):
        try:
            return args.func(args)
        except KeyboardInterrupt as e:  # before a run started: nothing to clean up
            say(f"\ninterrupted ({str(e) or 'SIGINT'}) before anything ran")
            return interrupts.exit_status(e)


if __name__ == "__main__":
    sys.exit(main())
