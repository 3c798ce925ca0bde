"""conftest's slow marks name real tests, and every module they touch keeps a
test in the fast loop: a name that no longer matches (a renamed test) would put
a heavy test back into `pytest -m "not slow"` without a word."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import SLOW_MODULES, SLOW_TESTS

TESTS = Path(__file__).parent


def _test_functions(module):
    tree = ast.parse((TESTS / f"{module}.py").read_text())
    return {node.name for node in tree.body
            if isinstance(node, ast.FunctionDef) and node.name.startswith("test_")}


@pytest.mark.parametrize("module", sorted(SLOW_TESTS))
def test_each_named_slow_test_exists_and_the_module_keeps_a_fast_one(module):
    assert module not in SLOW_MODULES, f"{module} is slow as a whole: name it in one place"
    functions = _test_functions(module)
    named = SLOW_TESTS[module]
    missing = sorted(n for n in named if n.split("[")[0] not in functions)
    assert not missing, f"tests/conftest.py SLOW_TESTS[{module!r}] names no test: {missing}"
    whole = {n for n in named if "[" not in n}
    assert functions - whole, f"{module}: every test is slow, so the fast loop never enters it"


@pytest.mark.slow            # collects six modules in a child pytest
def test_a_named_case_is_one_its_function_has():
    cases = {(m, n) for m, named in SLOW_TESTS.items() for n in named if "[" in n}
    modules = sorted({f"tests/{m}.py" for m, _ in cases})
    done = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q",
                           "-p", "no:cacheprovider", *modules],
                          capture_output=True, text=True, cwd=TESTS.parent, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    collected = {tuple(line.strip().removeprefix("tests/").split(".py::", 1))
                 for line in done.stdout.splitlines() if ".py::" in line}
    assert not sorted(cases - collected), sorted(cases - collected)
