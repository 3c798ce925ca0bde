"""The README's commands work as written (issue 26: "a fresh clone, following
only README.md, runs each documented command as written"). Every `showharness`
line of its ```bash blocks parses with today's flags; the ones that need no
network and finish in seconds run, from a fresh folder, as typed; the rest are
skipped by pattern, each with its reason."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from showharness_drake.cli import build_parser

README = Path(__file__).resolve().parents[1] / "README.md"

# (pattern, why it does not run here): anything not listed runs.
NOT_RUN = [
    (r"^make ", "builds a virtual environment"),
    (r"^export ", "sets a provider's API key"),
    (r"^pip install", "installs packages"),
    (r"pytest", "the test suite itself"),
    (r"--policy vlm|vlm:", "calls a model server"),
    (r"^showharness gumi", "serves the browser page until Ctrl-C"),
    (r"^showharness run ", "drives real arms"),
    (r"--trials 10|--episodes 200", "tens to hundreds of episodes"),
    (r"^showharness dataset export", "exports the 200-episode collection above"),
    (r"^showharness train|--policy ft", "needs a Qwen3.5 checkpoint (tests/test_ft_offline.py "
                                        "runs the loop on a tiny one)"),
    (r"^showharness analyze", "minutes of checks (tests/test_analysis.py)"),
]


def readme_commands(page: Path = README) -> list[str]:
    """Every command line of a page's ```bash blocks, comments dropped."""
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", page.read_text(), re.S):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words:
                lines.append(shlex.join(words))
    return lines


COMMANDS = readme_commands()
SHOWHARNESS = [c for c in COMMANDS if c.startswith("showharness ")]
# The pages the README links to: their commands must parse too (a synopsis
# with [optional] parts is not a command).
DOCUMENTED = sorted({f"{page.name}: {c}" for page in (README.parent / "docs").rglob("*.md")
                     for c in readme_commands(page)
                     if c.startswith("showharness ") and "[" not in c})


def why_not_run(command: str) -> str | None:
    return next((why for pattern, why in NOT_RUN if re.search(pattern, command)), None)


def test_the_readme_has_commands_and_every_one_is_run_or_skipped_for_a_reason():
    assert len(SHOWHARNESS) >= 10
    runs = [c for c in COMMANDS if why_not_run(c) is None]
    assert runs and all(c.startswith("showharness sim ") for c in runs), runs


@pytest.mark.parametrize("command", [f"README.md: {c}" for c in SHOWHARNESS] + DOCUMENTED)
def test_every_showharness_line_parses_with_todays_flags(command, capsys):
    try:
        build_parser().parse_args(shlex.split(command.split(": ", 1)[-1])[1:])
    except SystemExit as e:   # argparse's exit 2 on an unknown flag or a bad choice
        pytest.fail(f"`{command}` does not parse: {capsys.readouterr().err.strip()}"
                    f" (exit {e.code})")


@pytest.mark.slow
@pytest.mark.parametrize("command", [c for c in COMMANDS if why_not_run(c) is None])
def test_the_cheap_readme_commands_run_as_written(command, tmp_path):
    argv = [sys.executable, "-m", "showharness_drake.cli", *shlex.split(command)[1:]]
    done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    # 0: the task succeeded; 1: a script that does not do the task (README "Exit codes").
    assert done.returncode in (0, 1), done.stderr
    assert "error:" not in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert done.stdout.strip().splitlines()[-1].startswith("success=")
