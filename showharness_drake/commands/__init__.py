"""The `showharness` subcommands, one module each: its `add_parser(sub)` and
its `cmd_*` function; common.py holds what several of them share.
showharness_drake/cli.py assembles the parser and runs the chosen command."""
