"""Evaluation: suites of (task, condition) cells, a resumable parallel runner,
the paper-style table and plots.

    rows = run_suite(suite_cells("cross_task"), ["oracle", "random"], trials=10, seed=0,
                     workers=2, out=Path("runs/eval"), scenario_path="diagrams/franka_sim.yaml")
    write_report(rows, "runs/eval"); print(summary(rows))
"""

from showharness_drake.eval.report import summary, tabulate, write_report
from showharness_drake.eval.runner import (EvalError, EvalRuntimeError, PolicySpec, SuiteRows,
                                           parse_policy, read_results, run_suite, trial_seed)
from showharness_drake.eval.suites import (SUITES, Cell, UnknownConditionError, UnknownSuiteError,
                                           check_condition, suite_cells)

__all__ = ["Cell", "SUITES", "suite_cells", "check_condition", "UnknownSuiteError",
           "UnknownConditionError", "run_suite", "SuiteRows", "EvalError", "EvalRuntimeError",
           "PolicySpec", "parse_policy", "read_results", "trial_seed", "write_report", "summary",
           "tabulate"]
