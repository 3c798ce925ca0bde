"""The code-as-policy sandbox (agent/cap/sandbox.py) against hostile programs:
the static check refuses what it can see, the program's own process and the
harness's budgets end what only running shows, and the harness lives on."""

import time

import pytest

from showharness_drake.agent.cap.sandbox import (
    Call, End, ProgramRejected, ProgramRun, SandboxLimits, check_program)

API = ("locate", "move_to", "done")
FAST = SandboxLimits(wall_s=1.0, max_calls=20)


@pytest.mark.parametrize("text, why", [
    ("import os", "imports"),
    ("from os import path", "imports"),
    ("().__class__", "attribute"),
    ("p = locate('block')\np.real", "attribute"),
    ("__builtins__", "underscore"),
    ("x = _hidden", "underscore"),
    ("def _f():\n    pass", "underscore"),
    ("exec('1')", "exec() is not available"),
    ("eval('1')", "eval() is not available"),
    ("open('/etc/passwd')", "open() is not available"),
    ("getattr(1, 'real')", "getattr() is not available"),
    ("__import__('os')", "__import__() is not available"),
    ("f = locate\nf('block')", "f() is not available"),
    ("locate('a')[0]('b')", "only named functions"),
    ("try:\n    done()\nexcept:\n    pass", "try is not allowed"),
    ("g = lambda: 1", "lambda"),
    ("class A:\n    pass", "classes"),
    ("with x:\n    pass", "with is not allowed"),
    ("move_to(**{'x': 1})", "keyword unpacking"),
    ("def f(:\n", "syntax error"),
    ("x = (" * 300 + ")" * 300, ""),
    ("x = 1\n" * 5000, "characters"),
])
def test_check_refuses_the_class_of_escapes(text, why):
    with pytest.raises(ProgramRejected) as e:
        check_program(text, API)
    assert why in str(e.value)


def test_check_admits_a_plain_program():
    check_program("def over(p, h):\n    return (p[0], p[1], p[2] + h)\n"
                  "b = locate('block')\nfor h in [0.1, 0.0]:\n    q = over(b, h)\n    move_to(q[0], q[1], q[2])\n"
                  "xs = [abs(v) for v in b]\nif max(xs) > 0 and not len(xs) == 0:\n    done()", API)


def run_to_end(text: str, limits=FAST, answer=lambda call: [0.5, 0.1, 0.02]):
    run = ProgramRun(text, API, limits)
    calls = []
    while True:
        message = run.next()
        if isinstance(message, End):
            return message, calls, run
        calls.append(message)
        run.answer(answer(message))


@pytest.mark.parametrize("text, how, what", [
    ("while True:\n    pass", "timeout", "1 s cap"),
    ("x = 10 ** 10 ** 10", "timeout", "1 s cap"),
    ("x = [0] * 10 ** 10", "error", "MemoryError"),
    ("x = [0] * 10 ** 7\nwhile True:\n    x = x + x", "error", "MemoryError"),
    ("while True:\n    locate('block')", "calls", "more than 20"),
    ("def f(n):\n    return f(n + 1)\nf(0)", "error", "RecursionError"),
    ("x = 1 / 0", "error", "ZeroDivisionError"),
    ("x = y", "error", "NameError"),
])
def test_hostile_runs_end_the_program_not_the_harness(text, how, what):
    check_program(text, API)
    # An allocation that fails takes some CPU first; a loaded machine stretches
    # it, so those cases get room before the wall cap (they end far sooner).
    limits = SandboxLimits(wall_s=4.0, max_calls=20) if what == "MemoryError" else FAST
    start = time.monotonic()
    end, _, run = run_to_end(text, limits)
    assert end.how == how and what in end.text, end
    assert time.monotonic() - start < 8.0
    assert run._process.poll() is not None          # the program's process is gone


def test_an_error_names_the_line_and_a_refused_call_raises_inside():
    text = "p = locate('block')\nmove_to(p[0], p[1], -1.0)\ndone()"
    run = ProgramRun(text, API, FAST)
    assert run.next() == Call("locate", ("block",))
    run.answer([0.5, 0.1, 0.02])
    assert run.next() == Call("move_to", (0.5, 0.1, -1.0))
    run.answer(error="move_to blocked: below the table floor")
    end = run.next()
    assert end.how == "error" and end.line == 2 and "below the table floor" in end.message


def test_a_good_program_talks_the_protocol():
    end, calls, _ = run_to_end("p = locate('block')\nmove_to(p[0], p[1], p[2] + 0.1)\ndone()")
    assert end.how == "ok"
    assert [c.name for c in calls] == ["locate", "move_to", "done"]
    assert calls[1].args == (0.5, 0.1, pytest.approx(0.12))




def test_a_dropped_run_takes_its_process_along():
    import gc
    run = ProgramRun("p = locate('block')\ndone()", API, FAST)
    assert run.next() == Call("locate", ("block",))      # now waiting for its answer
    process = run._process
    del run
    gc.collect()
    assert process.poll() is not None


def test_the_programs_time_starts_when_its_process_is_ready(tmp_path, monkeypatch):
    # A loaded machine can take longer to start the program's interpreter than
    # the program's whole cap: that start is not the program's time.
    from showharness_drake.agent.cap import sandbox
    slow = tmp_path / "slow_runner.py"
    slow.write_text(f"import runpy, time\ntime.sleep(1.5)\n"
                    f"runpy.run_path({str(sandbox.RUNNER)!r}, run_name='__main__')\n")
    monkeypatch.setattr(sandbox, "RUNNER", slow)
    end, calls, _ = run_to_end("p = locate('block')\ndone()")
    assert end.how == "ok", end
    assert [c.name for c in calls] == ["locate", "done"]
    # ... and a process that never gets ready is a clear end, not a hang.
    monkeypatch.setattr(sandbox, "STARTUP_S", 0.5)
    end, _, run = run_to_end("done()")
    assert end.how == "timeout" and "did not start within 0.5 s" in end.text, end
    assert run._process.poll() is not None
