"""Which way the episode's rows and writes are imported: records.py and
durable.py sit low, the agent reaches none of data/, and only the reader
opens steps.jsonl and metadata.json for reading (in the tests too, apart from
those whose point is the files on disk)."""

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "showharness_drake"


def imported(path: Path, typing_too: bool = True) -> set[str]:
    """Every module `path` imports, at the top or inside a function (without
    `typing_too`, not those under `if TYPE_CHECKING:`)."""
    tree = ast.parse(path.read_text())
    if not typing_too:
        tree.body = [node for node in tree.body if not (
            isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING")]
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names |= {f"{node.module}.{alias.name}" for alias in node.names}
    return names


def test_the_agent_imports_nothing_of_data():
    offenders = {str(p.relative_to(PACKAGE)): sorted(n for n in imported(p)
                                                     if n.startswith("showharness_drake.data"))
                 for p in (PACKAGE / "agent").rglob("*.py")}
    assert {p: n for p, n in offenders.items() if n} == {}


def test_records_and_durable_stay_low():
    # No Drake, no agent, no data/ at run time: everything above may import them.
    for name in ("records.py", "durable.py", "protocol.py"):
        ours = {n for n in imported(PACKAGE / name, typing_too=False)
                if n.startswith(("pydrake", "showharness_drake"))}
        assert ours <= {"showharness_drake", "showharness_drake.interrupts"}, (name, ours)


def test_only_the_reader_parses_the_episode_files():
    # data/rollouts.py reads the original rollout layout's own metadata.json.
    readers = {"data/episodes.py", "data/episode_files.py", "data/recorder.py", "data/rollouts.py"}
    parse = re.compile(r"json\.loads?\(.*(steps\.jsonl|metadata\.json)|"
                       r"(steps\.jsonl|metadata\.json).*\.read_(text|bytes)\(")
    found = []
    for path in PACKAGE.rglob("*.py"):
        name = path.relative_to(PACKAGE).as_posix()
        if name in readers:
            continue
        text = path.read_text()
        found += [f"{name}: {m.group(0)}" for m in parse.finditer(text)]
        if re.search(r'"metadata\.json"', text) and "json.loads" in text:
            found.append(f"{name}: names metadata.json and parses JSON")
    assert found == []


# Tests whose point is the files on disk themselves: the format the reader
# reads, a file damaged on purpose, whole rows left after a failure.
RAW_READERS = {
    "test_episode_files.py": "the episode format itself",
    "test_episodes_reader.py": "the reader and the damaged files it refuses",
    "test_record_layers.py": "this check",
    "test_dataset.py": "a torn copy of steps.jsonl, made on purpose",
    "test_reliability.py": "strict JSON (no bare NaN) and whole rows after a full disk",
    "test_video.py": "whole rows on disk after a write error or a signal at every line",
    "test_protocol.py": "a refused resume leaves results.jsonl and run.json byte for byte",
    "test_dense_export.py": "torn and damaged copies of dense.jsonl, made on purpose",
    "test_ray_signals.py": "the rows on disk, torn or whole, after a stop at every line of the writers",
}


def test_tests_read_what_the_product_wrote_through_the_reader():
    # Episodes through data/episodes.py, results through eval/results.py.
    files = r"(steps\.jsonl|dense\.jsonl|metadata\.json|results\.jsonl)"
    parse = re.compile(rf"json\.loads?\(.*{files}|{files}.*\.read(_text|_bytes)?\(")
    found = []
    for path in sorted(Path(__file__).parent.rglob("*.py")):
        if path.name in RAW_READERS:
            continue
        found += [f"{path.name}: {m.group(0)}" for m in parse.finditer(path.read_text())]
    assert found == []
