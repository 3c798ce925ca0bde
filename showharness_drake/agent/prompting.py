"""Prompt text lives in files; this fills their named slots.

A slot is ``{name}`` (letters, digits, underscores). Filling is plain string
replacement, so JSON braces in the text stay as they are. A line that holds
nothing but a slot which renders empty is dropped entirely: that is what
makes a disabled plugin leave the prompt byte-identical to a prompt built
without it. A slot without a value is an error, not silence.
"""

from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path

from showharness_drake.paths import package_dir

# Package data of showharness_drake.agent (pyproject.toml ships every *.txt).
PROMPTS_DIR = package_dir(__package__) / "prompts"
PLUGINS_DIR = package_dir(__package__) / "plugins"

_PLACEHOLDER = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")
_SECTION = re.compile(r"^\[([a-z0-9_]+)\]\s*$")


class PromptError(KeyError):
    def __str__(self):
        return self.args[0]


@lru_cache(maxsize=None)
def read_text(path: Path) -> str:
    return path.read_text()


def prompt_text(name: str) -> str:
    return read_text(PROMPTS_DIR / f"{name}.txt").rstrip("\n")


@lru_cache(maxsize=None)
def sections(path: Path) -> dict[str, str]:
    """A text file split at ``[section]`` header lines."""
    out: dict[str, list[str]] = {}
    current = None
    for line in read_text(path).splitlines():
        m = _SECTION.match(line)
        if m:
            current = m.group(1)
            out[current] = []
        elif current is not None:
            out[current].append(line)
    return {k: "\n".join(v).strip("\n") for k, v in out.items()}


def plugin_sections(plugin: str) -> dict[str, str]:
    return sections(PLUGINS_DIR / f"{plugin}.txt")


def prompt_sections(name: str) -> dict[str, str]:
    return sections(PROMPTS_DIR / f"{name}.txt")


def render(template: str, values: dict[str, str]) -> str:
    """Fill every slot of `template` from `values` (all must be given)."""
    lines = []
    for line in template.split("\n"):
        names = _PLACEHOLDER.findall(line)
        for name in names:
            if name not in values:
                raise PromptError(f"prompt slot {{{name}}} has no value")
        stripped = line.strip()
        only = _PLACEHOLDER.fullmatch(stripped)
        if only and values[only.group(1)] == "":
            continue
        lines.append(_PLACEHOLDER.sub(lambda m: str(values[m.group(1)]), line))
    return "\n".join(lines)


def repair_prompt(original: str, problem: str, answer: str, contract: str) -> str:
    """The original request again (so the model keeps its context), then
    what was wrong with its answer."""
    return original + "\n\n" + render(prompt_text("repair"), {
        "problem": problem, "answer": answer, "output_contract": contract})
