"""The errors of an evaluation run, below every other eval module."""


class EvalError(ValueError):
    """Bad input to an evaluation run (a policy, a cell, the out folder); nothing ran."""


class EvalRuntimeError(RuntimeError):
    """The run could not go on (a worker could not start)."""
