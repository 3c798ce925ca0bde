"""The child side of the code-as-policy sandbox: runs one checked program.

Started by sandbox.ProgramRun as `python -I -S runner.py` (no site, no
PYTHONPATH, no project imports: only the standard library), it reads one JSON
line {"program", "api", "memory_bytes", "cpu_s"}, limits its own address space
and CPU time, says {"ready": true} and runs the program with a few safe builtins and the API
names. Each API call is a JSON line to stdout ({"call", "args"}) answered by
one JSON line on stdin ({"value"} or {"error"}; an error raises inside the
program). The last line says how the program ended: {"end": "ok"} or
{"end": "error", "error", "line"}. The static check (sandbox.check_program)
already refused imports, attributes and dunder names; this process is the
second wall, for what only running can show (an endless loop, a huge list).
"""

import builtins
import json
import math
import resource
import sys

# The builtins a program may call; the static check names the same set.
SAFE_BUILTINS = ("abs", "min", "max", "round", "len", "range", "float", "int", "bool", "sum",
                 "enumerate", "zip", "list", "tuple", "sorted", "reversed", "any", "all")
MAX_NAME = 100        # characters of an object name sent to locate()


class PrimitiveError(Exception):
    """A primitive the harness refused or the arm could not do."""


def _send(out, message: dict) -> None:
    out.write(json.dumps(message) + "\n")
    out.flush()


def _argument(value):
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise PrimitiveError(f"arguments are numbers or a name, got {type(value).__name__}")
    if isinstance(value, float) and not math.isfinite(value):
        raise PrimitiveError(f"argument {value} is not finite")
    if isinstance(value, str) and len(value) > MAX_NAME:
        raise PrimitiveError(f"a name is at most {MAX_NAME} characters")
    return value


def _primitive(name, inp, out):
    def call(*args):
        _send(out, {"call": name, "args": [_argument(a) for a in args]})
        line = inp.readline()
        if not line:
            raise SystemExit(0)           # the harness went away
        reply = json.loads(line)
        if "error" in reply:
            raise PrimitiveError(reply["error"])
        value = reply.get("value")
        return tuple(value) if isinstance(value, list) else value
    call.__name__ = name
    return call


def _line_of(error: BaseException) -> int | None:
    tb = error.__traceback__
    line = None
    while tb is not None:
        if tb.tb_frame.f_code.co_filename == "<program>":
            line = tb.tb_lineno
        tb = tb.tb_next
    return line


def main() -> None:
    inp, out = sys.stdin, sys.stdout
    sys.stdout = sys.stderr           # nothing but the protocol on the real stdout
    start = json.loads(inp.readline())
    memory = int(start["memory_bytes"])
    resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    cpu = int(math.ceil(start["cpu_s"]))
    resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + 1))
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))   # no file grows
    scope = {"__builtins__": {name: getattr(builtins, name) for name in SAFE_BUILTINS}}
    scope.update({name: _primitive(name, inp, out) for name in start["api"]})
    try:
        code = compile(start["program"], "<program>", "exec")
        _send(out, {"ready": True})   # the program's own time starts now
        exec(code, scope)
    except SystemExit:
        raise
    except BaseException as e:  # the program's own failure is the message, not a crash
        text = f"{type(e).__name__}: {e}"[:500]
        _send(out, {"end": "error", "error": text, "line": _line_of(e)})
        return
    _send(out, {"end": "ok"})


if __name__ == "__main__":
    main()
