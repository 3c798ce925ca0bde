"""`--help` that shows every flag's default: one formatter for every
subcommand's parser, set once by cli.build_parser."""

from __future__ import annotations

import argparse


def no_default(value) -> bool:
    """Nothing worth showing: no value, an off switch, an empty text (0 is shown)."""
    return value is None or value is False or value == "" or value == argparse.SUPPRESS


class DefaultsFormatter(argparse.HelpFormatter):
    """argparse's formatter, with " (default: X)" after an option's help unless
    the help already says its default or there is none worth showing
    (ArgumentDefaultsHelpFormatter would also print "default: None")."""

    def _get_help_string(self, action) -> str:
        text = action.help or ""
        if not action.option_strings or "default" in text or no_default(action.default):
            return text
        return f"{text} (default: %(default)s)"


def subparsers(parser: argparse.ArgumentParser, name: str = ""):
    """(command line, parser) of every subcommand under `parser`, nested ones too."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for command, child in action.choices.items():
                line = f"{name} {command}".strip()
                yield line, child
                yield from subparsers(child, line)


def show_defaults(parser: argparse.ArgumentParser) -> None:
    for _, child in subparsers(parser):
        child.formatter_class = DefaultsFormatter
