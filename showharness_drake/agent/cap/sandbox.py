"""The code-as-policy sandbox: a model's program checked, then run apart.

Two walls. `check_program` parses the text with `ast` and admits only a
whitelist of node types: assignments, arithmetic, comparisons, if / for /
while, plain functions, lists and tuples, subscripts, calls of the API
names, of a few safe builtins (runner.SAFE_BUILTINS) or of the program's own
functions. No imports, no attribute access at all (the API is functions), no
name that starts with an underscore, no exec / eval / open / getattr (they
are not among the names). `ProgramRun` then runs the checked text in its own
Python process (runner.py: isolated mode, no site, only the standard
library) under an address-space limit, a CPU limit and no file writes, and
the harness side holds a wall-time budget and a primitive-call cap: what
running alone can show (an endless loop, a huge list, a deep recursion)
ends that process and the turn, never the harness.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import os
import select
import signal
import subprocess
import sys
import time
import weakref
from pathlib import Path

from showharness_drake.agent.cap.runner import SAFE_BUILTINS

RUNNER = Path(__file__).with_name("runner.py")
MAX_LINE = 65536          # bytes of one message from the program's process
# The program process's interpreter start and set-up, before its program runs:
# not the program's own time (a loaded machine can take a second to start it).
STARTUP_S = 30.0

_NODES = (
    ast.Module, ast.Expr, ast.Assign, ast.AugAssign, ast.For, ast.While, ast.If, ast.Break,
    ast.Continue, ast.Pass, ast.FunctionDef, ast.Return, ast.arguments, ast.arg,
    ast.Name, ast.Load, ast.Store, ast.Constant, ast.Tuple, ast.List, ast.Subscript, ast.Slice,
    ast.BinOp, ast.UnaryOp, ast.BoolOp, ast.Compare, ast.IfExp, ast.Call, ast.keyword,
    ast.ListComp, ast.GeneratorExp, ast.comprehension,
    ast.Add, ast.Sub, ast.Mult, ast.Div, ast.FloorDiv, ast.Mod, ast.Pow, ast.USub, ast.UAdd,
    ast.Not, ast.And, ast.Or, ast.Eq, ast.NotEq, ast.Lt, ast.LtE, ast.Gt, ast.GtE, ast.In,
    ast.NotIn, ast.Is, ast.IsNot,
)
_WHY = {ast.Import: "imports are not allowed", ast.ImportFrom: "imports are not allowed",
        ast.Attribute: "attribute access is not allowed (the API is plain functions)",
        ast.Lambda: "lambda is not allowed (write a def)",
        ast.Try: "try is not allowed: a refused primitive ends the program",
        ast.Global: "global is not allowed", ast.Nonlocal: "nonlocal is not allowed",
        ast.With: "with is not allowed", ast.ClassDef: "classes are not allowed",
        ast.Raise: "raise is not allowed", ast.Delete: "del is not allowed"}


@dataclasses.dataclass(frozen=True)
class SandboxLimits:
    max_chars: int = 20_000              # program text
    max_calls: int = 200                 # primitive calls per program
    wall_s: float = 5.0                  # the program's own running time, summed over its waits
    memory_bytes: int = 512 * 1024 ** 2  # the program process's address space


class ProgramRejected(ValueError):
    """The program text failed the static check (nothing was run)."""

    def __init__(self, reason: str, line: int | None = None):
        super().__init__(f"line {line}: {reason}" if line else reason)
        self.reason, self.line = reason, line


def check_program(text: str, api: tuple[str, ...], limits: SandboxLimits = SandboxLimits()) -> None:
    """Raise ProgramRejected unless `text` keeps to the whitelist."""
    if len(text) > limits.max_chars:
        raise ProgramRejected(f"the program has {len(text)} characters, "
                              f"more than the limit {limits.max_chars}")
    try:
        tree = ast.parse(text, "<program>")
    except SyntaxError as e:
        raise ProgramRejected(f"syntax error: {e.msg}", e.lineno) from None
    except (ValueError, RecursionError, MemoryError) as e:
        raise ProgramRejected(f"cannot be parsed: {type(e).__name__}") from None
    defined = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    callable_names = set(api) | set(SAFE_BUILTINS) | defined
    for node in ast.walk(tree):
        line = getattr(node, "lineno", None)
        if not isinstance(node, _NODES):
            raise ProgramRejected(_WHY.get(type(node), f"{type(node).__name__} is not allowed"),
                                  line)
        names = ([node.id] if isinstance(node, ast.Name) else
                 [node.name] if isinstance(node, ast.FunctionDef) else
                 [node.arg] if isinstance(node, (ast.arg, ast.keyword)) and node.arg else [])
        for name in names:
            if name.startswith("_"):
                raise ProgramRejected(f"name {name!r}: names may not start with an underscore",
                                      line)
        if isinstance(node, ast.FunctionDef) and (node.decorator_list or node.returns):
            raise ProgramRejected("decorators and annotations are not allowed", line)
        if isinstance(node, ast.arg) and node.annotation is not None:
            raise ProgramRejected("annotations are not allowed", line)
        if isinstance(node, ast.keyword) and node.arg is None:
            raise ProgramRejected("**keyword unpacking is not allowed", line)
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name):
                raise ProgramRejected("only named functions may be called", line)
            if node.func.id not in callable_names:
                raise ProgramRejected(
                    f"{node.func.id}() is not available; call the API "
                    f"({', '.join(api)}) or {', '.join(SAFE_BUILTINS)}", line)


@dataclasses.dataclass(frozen=True)
class Call:
    name: str
    args: tuple


@dataclasses.dataclass(frozen=True)
class End:
    """How a program ended: ok | error (its own exception) | timeout |
    calls (past the primitive cap) | crashed (its process died)."""

    how: str
    message: str = ""
    line: int | None = None

    @property
    def text(self) -> str:
        where = f" (line {self.line})" if self.line else ""
        return f"{self.how}: {self.message}{where}" if self.message else self.how


class ProgramRun:
    """One checked program running in its own process. `next()` waits for its
    next primitive call (or its end) within what is left of the wall budget;
    `answer()` replies to that call. The process is killed on any end."""

    def __init__(self, text: str, api: tuple[str, ...], limits: SandboxLimits = SandboxLimits()):
        self.limits = limits
        self.calls = 0
        self.wall_left = limits.wall_s
        self.ended: End | None = None
        self._ready = False           # the process said it is about to run the program
        self._buffer = b""
        self._process = subprocess.Popen(
            [sys.executable, "-I", "-S", str(RUNNER)], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, close_fds=True,
            start_new_session=True, env={})      # no API key or path reaches the program
        # A run dropped mid-program (the episode hit its step cap) takes its process along.
        weakref.finalize(self, _kill, self._process)
        self._write({"program": text, "api": list(api), "memory_bytes": limits.memory_bytes,
                     "cpu_s": limits.wall_s})

    def next(self) -> Call | End:
        if self.ended is not None:
            return self.ended
        message = None
        if not self._ready:
            message = self._read_line(STARTUP_S, f"the program process did not start within "
                                                 f"{STARTUP_S:g} s")
            self._ready = True
            if message == {"ready": True}:
                message = None        # else: it ended before running (its compile failed)
        if message is None:
            start = time.monotonic()
            try:
                message = self._read_line(self.wall_left, f"the program ran past its "
                                                          f"{self.limits.wall_s:g} s cap")
            finally:
                self.wall_left -= time.monotonic() - start
        if isinstance(message, End):
            return self._end(message)
        if "end" in message:
            if message["end"] == "ok":
                return self._end(End("ok"))
            return self._end(End("error", str(message.get("error", "")), message.get("line")))
        name, args = message.get("call"), message.get("args")
        if not isinstance(name, str) or not isinstance(args, list):
            return self._end(End("crashed", "the program process sent a message out of protocol"))
        self.calls += 1
        if self.calls > self.limits.max_calls:
            return self._end(End("calls", f"more than {self.limits.max_calls} primitive calls"))
        return Call(name, tuple(args))

    def answer(self, value=None, error: str | None = None) -> None:
        if self.ended is None:
            self._write({"error": error} if error is not None else {"value": value})

    def close(self) -> None:
        _kill(self._process)
        for stream in (self._process.stdin, self._process.stdout):
            try:
                stream.close()
            except OSError:
                pass

    # -- the pipe ----------------------------------------------------------------------
    def _end(self, end: End) -> End:
        self.ended = end
        self.close()
        return end

    def _write(self, message: dict) -> None:
        try:
            self._process.stdin.write((json.dumps(message) + "\n").encode())
            self._process.stdin.flush()
        except (BrokenPipeError, OSError):
            pass             # the process is gone: the next read says how

    def _read_line(self, budget: float, late: str) -> dict | End:
        """The next message within `budget` seconds; `late` says what a timeout means."""
        fd = self._process.stdout.fileno()
        deadline = time.monotonic() + max(budget, 0.0)
        while b"\n" not in self._buffer:
            if len(self._buffer) > MAX_LINE:
                return End("crashed", f"the program process sent more than {MAX_LINE} bytes")
            left = deadline - time.monotonic()
            if left <= 0:
                return End("timeout", late)
            ready, _, _ = select.select([fd], [], [], left)
            if not ready:
                continue
            chunk = os.read(fd, 4096)
            if not chunk:
                code = self._process.wait()
                if code == -signal.SIGXCPU:   # the kernel's side of the same time cap
                    return End("timeout", f"the program ran past its {self.limits.wall_s:g} s "
                                          "cap (its CPU limit)")
                return End("crashed", f"the program process ended with code {code}")
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        try:
            message = json.loads(line)
        except ValueError:
            message = None
        if not isinstance(message, dict):
            return End("crashed", "the program process sent a message out of protocol")
        return message


def _kill(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.kill()
    process.wait()
