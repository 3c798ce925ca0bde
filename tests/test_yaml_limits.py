"""YAML bombs (docs/reliability.md, "Inputs refused before anything runs"):
every loader refuses an alias bomb of any shape, an alias inside its own
anchor, a huge or deeply nested file at once, with one error line naming the
file. Loads run in a subprocess with a timeout, so a regression fails the
test instead of hanging the suite."""

import json
import subprocess
import sys

import pytest

from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.yaml_limits import MAX_BYTES

CLI = [sys.executable, "-m", "showharness_drake.cli"]


def _levels(first: str, level, count: int = 9) -> str:
    """`count` anchored levels, each naming the previous one nine times."""
    lines = [f"a0: &a0 {first}"]
    lines += [f"a{i}: &a{i} {level(f'*a{i - 1}', i)}" for i in range(1, count)]
    return "\n".join(lines) + "\n"


BOMBS = {
    # the probe's: nine levels of nine aliases, in flow sequences (550 bytes)
    "deep": _levels("[lol]", lambda prev, i: "[" + ", ".join([prev] * 9) + "]"),
    # one level, many aliases of one big anchor
    "wide": "a: &a [" + ", ".join(["x"] * 200) + "]\nb: [" + ", ".join(["*a"] * 200) + "]\n",
    # aliases as (complex) mapping keys
    "keys": _levels("[k]", lambda prev, i: "{" + ", ".join(f"? [{prev}, {j}] : {j}"
                                                            for j in range(9)) + "}"),
    # block style, sequences of aliases
    "block": "a0: &a0 [x]\n" + "".join(f"a{i}: &a{i}\n" + f"  - *a{i - 1}\n" * 9
                                        for i in range(1, 9)),
    # merge keys: each level merges the previous nine times (yaml's own
    # flatten_mapping does that work before any check of ours could)
    "merge": _levels("{x: 1}", lambda prev, i: "{<<: [" + ", ".join([prev] * 9) + f"], k{i}: 1}}",
                     count=12),
    # an alias inside its own anchor: an endless tree
    "recursive": "a: &a [1, *a]\n",
    "recursive_merge": "a: &a {x: 1, <<: *a}\n",
    # plain structures, no alias
    "flat": "a: [" + ", ".join(["1"] * 20000) + "]\n",
    "nested_flow": "a: " + "[" * 50000 + "]" * 50000 + "\n",
    "nested_block": "".join("  " * i + f"k{i}:\n" for i in range(200)) + "  " * 200 + "v: 1\n",
    "huge": "a: '" + "x" * (MAX_BYTES + 10) + "'\n",
}
REASONS = {"recursive": "inside its own anchor", "recursive_merge": "inside its own anchor",
           "nested_flow": "nests deeper than", "nested_block": "nests deeper than",
           "huge": "bytes; a configuration file may have at most"}


def test_the_probe_bomb_is_small():
    assert len(BOMBS["deep"]) < 600


def _load_in_subprocess(loader: str, path) -> dict:
    """Run `loader(path)` in a fresh interpreter; its error and load time."""
    code = f"""
import json, time
from pathlib import Path
from showharness_drake.config_errors import ConfigError
{loader}
start = time.perf_counter()
try:
    load(Path({str(path)!r}))
    error = None
except ConfigError as e:
    error = str(e)
print(json.dumps({{"error": error, "seconds": time.perf_counter() - start}}))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


LOADERS = {
    "scenario": "from showharness_drake.scenario import load_scenario as load",
    "backend": "from showharness_drake.agent.backends.profiles import load_profile as load",
    "train": ("from showharness_drake.train.config import load_config\n"
              "load = lambda path: load_config(path, {})"),
    # An embodiment file alone (config_helpers.load_embodiment, the tests' way in).
    "embodiment": ("from pathlib import Path\n"
                   "from showharness_drake.config_errors import load_typed\n"
                   "from showharness_drake.embodiment import EmbodimentSpec\n"
                   "load = lambda path: load_typed(EmbodimentSpec, Path(path), root='embodiment')"),
}


@pytest.mark.parametrize("shape", sorted(BOMBS))
@pytest.mark.parametrize("loader", sorted(LOADERS))
def test_every_loader_refuses_a_bomb_in_well_under_a_second(tmp_path, loader, shape):
    path = tmp_path / "bomb.yaml"
    path.write_text(BOMBS[shape])
    result = _load_in_subprocess(LOADERS[loader], path)
    assert result["error"] is not None, shape
    assert str(path) in result["error"]
    assert REASONS.get(shape, "once its aliases are expanded") in result["error"]
    assert result["seconds"] < 0.75, result


@pytest.mark.parametrize("argv,root", [
    (["sim", "--scenario", "{path}", "--policy", "scripted", "--tokens", "DONE"], "scenario"),
    (["sim", "--policy", "vlm", "--backend", "{path}"], "backend"),
    (["train", "--config", "{path}"], "train"),
    (["eval", "--suite", "smoke", "--scenario", "{path}", "--trials", "1"], "scenario"),
])
def test_the_cli_names_the_bomb_file_in_one_error_line(tmp_path, argv, root):
    path = tmp_path / "bomb.yaml"
    path.write_text(BOMBS["deep"])
    argv = [a.replace("{path}", str(path)) for a in argv] + ["--out", str(tmp_path / "out")]
    done = subprocess.run(CLI + argv, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"error: {root}: {path} has more than"), lines[0]
    assert not (tmp_path / "out").exists()


def test_aliases_within_the_limits_still_load(tmp_path):
    """A scenario that shares one directive through an alias (a few hundred
    nodes once expanded) loads as before, and quickly: the checks after the
    limit walk a bounded tree."""
    text = DEFAULT_SCENARIO.read_text()
    assert "- add_model:\n    name: block" in text and "\n# The table top" in text
    text = text.replace("- add_model:\n    name: block", "- &block\n  add_model:\n    name: block", 1)
    text = text.replace("\n# The table top", "\n- *block\n# The table top", 1)
    path = tmp_path / "aliased.yaml"
    path.write_text(text)
    loader = ("from showharness_drake.scenario import load_scenario\n"
              "def load(path):\n"
              "    blocks = [d for d in load_scenario(path).directives\n"
              "              if d.add_model and d.add_model.name == 'block']\n"
              "    assert len(blocks) == 2, blocks")
    result = _load_in_subprocess(loader, path)
    assert result["error"] is None and result["seconds"] < 5, result
