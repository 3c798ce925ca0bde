"""`--help` of every subcommand (docs/usage.md): every flag and argument has a
help text, and every flag with a default shows it. Walks the real parsers, so a
flag added later without help fails here."""

import argparse

import pytest

from showharness_drake.cli import build_parser
from showharness_drake.commands.help_format import no_default, subparsers
from showharness_drake.commands.train import TRAIN_FLAGS

COMMANDS = dict(subparsers(build_parser()))
SKIP = (argparse._HelpAction, argparse._SubParsersAction)


def help_lines(parser):
    """(option, its expanded help) of every argument, as --help prints it."""
    formatter = parser._get_formatter()
    for action in parser._actions:
        if not isinstance(action, SKIP):
            yield (action.option_strings or [action.dest])[0], action, (
                formatter._expand_help(action) if action.help else "")


def test_every_subcommand_is_walked():
    assert {"sim", "eval", "gumi", "run", "dataset collect", "dataset export", "dataset import",
            "dataset stats", "train", "analyze"} <= set(COMMANDS)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_flag_has_help_and_shows_its_default(command):
    missing, hidden = [], []
    for option, action, text in help_lines(COMMANDS[command]):
        if not text.strip():
            missing.append(option)
        elif not no_default(action.default) and str(action.default) not in text:
            hidden.append(f"{option} (default {action.default!r}): {text}")
    assert not missing, f"showharness {command}: no help for {missing}"
    assert not hidden, f"showharness {command}: the default is not shown: {hidden}"


def test_train_shows_the_recipe_defaults_without_overriding_the_config_file():
    from showharness_drake.train.config import TrainConfig
    parser = COMMANDS["train"]
    shown = {option: (action, text) for option, action, text in help_lines(parser)}
    for name in TRAIN_FLAGS:
        action, text = shown[f"--{name.replace('_', '-')}"]
        assert action.default is None        # a flag left out keeps the --config file's value
        assert f"default: {getattr(TrainConfig(), name)}," in text


def test_help_prints_the_defaults(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["sim", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--seed SEED the episode's seed" in text and "(default: 0)" in text
    assert "(default: block_to_plate)" in text and "(default: None)" not in text
