"""Evaluation: suites of (task, condition) cells, a resumable parallel runner,
the paper-style table and plots.

    rows = run_suite(suite_cells("cross_task"), ["oracle", "random"], trials=10, seed=0,
                     workers=2, out=Path("runs/eval"), scenario_path="diagrams/franka_sim.yaml")
    write_report(rows, "runs/eval"); print(summary(rows))
"""

from showharness_drake.eval.report import summary, tabulate, write_report
from showharness_drake.eval.columns import PolicySpec, parse_policy
from showharness_drake.eval.errors import EvalError, EvalRuntimeError
from showharness_drake.eval.results import read_results
from showharness_drake.eval.runner import SuiteRows, run_suite
from showharness_drake.eval.suites import (SUITES, Cell, UnknownConditionError, UnknownSuiteError,
                                           check_condition, suite_cells)
from showharness_drake.eval.trials import trial_seed

__all__ = ["Cell", "SUITES", "suite_cells", "check_condition", "UnknownSuiteError",
           "UnknownConditionError", "run_suite", "SuiteRows", "EvalError", "EvalRuntimeError",
           "PolicySpec", "parse_policy", "read_results", "trial_seed", "write_report", "summary",
           "tabulate"]
