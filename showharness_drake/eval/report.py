"""Tables and plots from the rows of a run, shaped like the paper's Table 2.

    <out>/summary.md            rows = task (and condition), columns = policies,
    <out>/summary.csv           cells "successes/trials (mean steps over successes)", an "all" row
    <out>/success_per_task.png  success rate per task, one bar per policy
    <out>/steps_per_task.png    mean steps of the successful trials, error bars = std

`summary(rows)` is the short text version printed at the end of a run.

Only the policy's own successes and failures are scored. An error row (a
trial that raised, or whose model server failed: 5xx, timeouts, refused
connections) counts in no rate or mean; it is shown next to the cell
("[1 error]") and listed under "Not scored" until --retry-errors reruns it.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import shlex
from pathlib import Path
from urllib.parse import quote

import numpy as np

from showharness_drake.eval.suites import DEFAULT_CONDITION
from showharness_drake.protocol import UNRECORDED, EpisodeProtocol

HELD_OUT_MARK = "†"
INFRASTRUCTURE = "infrastructure"    # error_kind of a row whose model server failed


@dataclasses.dataclass
class CellStats:
    trials: int = 0              # scored: the policy's own successes and failures
    successes: int = 0
    errors: int = 0              # error rows, not scored
    infrastructure: int = 0      # of the errors, the model server's failures
    success_steps: list = dataclasses.field(default_factory=list)
    collisions: int | None = None     # arm-arm collisions, on multi-arm rigs

    def add(self, row: dict) -> None:
        if row.get("reason") == "error":
            self.errors += 1
            self.infrastructure += row.get("error_kind") == INFRASTRUCTURE
            return
        self.trials += 1
        if row.get("success"):
            self.successes += 1
            self.success_steps.append(row["steps"])
        if row.get("collisions") is not None:
            self.collisions = (self.collisions or 0) + int(row["collisions"])

    @property
    def rate(self) -> float:
        return self.successes / self.trials if self.trials else math.nan

    @property
    def mean_steps(self) -> float:
        return float(np.mean(self.success_steps)) if self.success_steps else math.nan

    @property
    def std_steps(self) -> float:
        # Sample standard deviation: undefined for fewer than two successes.
        return float(np.std(self.success_steps, ddof=1)) if len(self.success_steps) > 1 else math.nan

    def text(self) -> str:
        if not self.trials and not self.errors:
            return "–"
        steps = f"{self.mean_steps:.1f}" if self.success_steps else "–"
        hits = f" [{self.collisions} coll.]" if self.collisions is not None else ""
        errors = f" [{self.errors} error{'s' if self.errors != 1 else ''}]" if self.errors else ""
        return f"{self.successes}/{self.trials} ({steps}){hits}{errors}"


def _held_out(task: str) -> bool:
    from showharness_drake.tasks.registry import TASKS
    return bool(getattr(TASKS.get(task), "held_out", False))


def _label(task: str, condition: str, scenario: str = "") -> str:
    name = task + (HELD_OUT_MARK if _held_out(task) else "")
    name = name if condition == DEFAULT_CONDITION else f"{name} [{condition}]"
    return f"{name} @ {scenario}" if scenario else name


def _cell_of(row: dict) -> tuple[str, str, str]:
    return row["task"], row["condition"], row.get("scenario", "")


@dataclasses.dataclass
class Table:
    policies: list[str]
    cells: list[tuple[str, str, str]]                    # (task, condition, scenario), row order
    stats: dict[tuple[str, str, str], dict[str, CellStats]]
    total: dict[str, CellStats]
    # Cells on named scenarios (the cross-embodiment rows): totals per scenario.
    per_scenario: dict[str, dict[str, CellStats]] = dataclasses.field(default_factory=dict)


def tabulate(rows: list[dict], policies: list[str] | None = None) -> Table:
    """Group rows by (task, condition, scenario) and policy, in first-appearance order."""
    policies = list(policies) if policies else list(dict.fromkeys(r["policy"] for r in rows))
    cells = list(dict.fromkeys(_cell_of(r) for r in rows))
    stats = {cell: {p: CellStats() for p in policies} for cell in cells}
    total = {p: CellStats() for p in policies}
    per_scenario = {c[2]: {p: CellStats() for p in policies} for c in cells if c[2]}
    for row in rows:
        if row["policy"] not in total:
            continue
        stats[_cell_of(row)][row["policy"]].add(row)
        total[row["policy"]].add(row)
        if row.get("scenario"):
            per_scenario[row["scenario"]][row["policy"]].add(row)
    return Table(policies, cells, stats, total, per_scenario)


def _table_rows(table: Table) -> list[list[str]]:
    body = [[_label(*cell)] + [table.stats[cell][p].text() for p in table.policies]
            for cell in table.cells]
    if len(table.per_scenario) > 1:    # one row per arm, as the paper's cross-embodiment rows
        for scenario, stats in table.per_scenario.items():
            body.append([f"all @ {scenario}"] + [stats[p].text() for p in table.policies])
    body.append(["all"] + [table.total[p].text() for p in table.policies])
    body.append(["all (% success)"] + [f"{100 * table.total[p].rate:.1f}" if table.total[p].trials
                                       else "–" for p in table.policies])
    return body


def _markdown_table(header: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + [":---:"] * (len(header) - 1)) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines)


def _policy_totals(table: Table, rows: list[dict]) -> tuple[list[str], list[list[str]]]:
    header = ["policy", "scored trials", "successes", "success %", "mean steps (successes)",
              "errors (infrastructure)", "invalid answers / decisions", "tokens", "cost (USD)"]
    body = []
    for p in table.policies:
        mine = [r for r in rows if r["policy"] == p]
        t = table.total[p]
        costs = [r["cost_usd"] for r in mine if r.get("cost_usd") is not None]
        decisions = sum(r.get("decisions") or 0 for r in mine)
        invalid = sum(r.get("invalid_answers") or 0 for r in mine)
        body.append([p, str(t.trials), str(t.successes),
                     f"{100 * t.rate:.1f}" if t.trials else "–",
                     f"{t.mean_steps:.1f} ± {t.std_steps:.1f}" if t.success_steps else "–",
                     f"{t.errors} ({t.infrastructure})",
                     f"{invalid}/{decisions}" if decisions else "–",
                     str(sum(r.get("tokens") or 0 for r in mine)),
                     f"{sum(costs):.4f}" if costs else "–"])
    return header, body


def _error_rows(rows: list[dict], policies: list[str]) -> tuple[list[str], list[list[str]]]:
    header = ["policy", "task", "condition", "trial", "kind", "detail"]
    body = []
    for r in rows:
        if r.get("reason") != "error" or r["policy"] not in policies:
            continue
        detail = " ".join(str(r.get("detail") or "").split()).replace("|", "\\|")
        body.append([r["policy"], r["task"], r["condition"], str(r["trial"]),
                     r.get("error_kind") or "error",
                     detail if len(detail) <= 160 else detail[:157] + "..."])
    return header, body


def _trials_section(rows: list[dict], out: Path, policies: list[str]) -> list[str]:
    """One line per trial: its result, a link to its episode folder (relative
    to summary.md) and the command that opens it in the browser viewer."""
    trials = [r for r in rows if r["policy"] in policies and r.get("episode")]
    if not trials:
        return []
    body = []
    for r in trials:
        result = "error" if r.get("reason") == "error" else (
            "success" if r.get("success") else "failure")
        command = shlex.join(["showharness", "view", str(Path(out) / r["episode"])])
        body.append([r["policy"], _label(*_cell_of(r)), str(r["trial"]), result,
                     str(r.get("steps", "–")),
                     f"[{Path(r['episode']).name}]({quote(r['episode'], safe='/@+=')}/)",
                     f"`{command}`"])
    header = ["policy", "task", "trial", "result", "steps", "episode", "open it"]
    return ["## Trials", "", f"`showharness view {shlex.quote(str(out))}` lists them all.", "",
            _markdown_table(header, [[c.replace("|", "\\|") for c in r] for r in body]), ""]


_PROTOCOL_NOTES = {
    EpisodeProtocol.UNTIL_DONE.value: "until_done (the paper's: an episode runs until the policy "
                                      "says DONE or the step cap; success is judged after DONE's "
                                      "settle time, a timeout is a failure)",
    EpisodeProtocol.STOP_ON_SUCCESS.value: "stop_on_success (an episode ends the moment the "
                                           "task's success check holds)"}


def _protocol_note(rows: list[dict]) -> str:
    recorded = sorted({r.get("protocol", UNRECORDED.value) for r in rows}) or [
        EpisodeProtocol.UNTIL_DONE.value]
    return "Protocol: " + "; ".join(_PROTOCOL_NOTES.get(p, p) for p in recorded) + "."


def write_report(rows: list[dict], out: Path, policies: list[str] | None = None) -> dict[str, Path]:
    """Write summary.md, summary.csv and the two plots into `out`; return their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = tabulate(rows, policies)
    header = ["task"] + table.policies
    body = _table_rows(table)

    any_held_out = any(_held_out(cell[0]) for cell in table.cells)
    trials = sorted({s.trials for cell in table.stats.values() for s in cell.values() if s.trials})
    notes = [f"Cells: successes/trials (mean steps over the successful trials); "
             f"{'/'.join(map(str, trials)) or 0} trials per cell."]
    if any_held_out:
        notes.append(f"{HELD_OUT_MARK}: held-out task (unseen in fine-tuning).")
    notes.append(_protocol_note(rows))
    errors = sum(t.errors for t in table.total.values())
    if errors:
        infrastructure = sum(t.infrastructure for t in table.total.values())
        notes.append(f"{errors} trial(s) ended in an error and are not scored: {infrastructure} "
                     f"by the model server's failure (infrastructure), {errors - infrastructure} "
                     "by the harness's (the traceback is in the episode folder's error.txt). "
                     "Rerun them with --retry-errors.")
    totals_header, totals_body = _policy_totals(table, rows)
    md = ["# Evaluation summary", "", _markdown_table(header, body), "", *notes, "",
          "## Per policy", "", _markdown_table(totals_header, totals_body), ""]
    if errors:
        md += ["## Not scored", "", _markdown_table(*_error_rows(rows, table.policies)), ""]
    md += _trials_section(rows, out, table.policies)
    paths = {"summary.md": out / "summary.md", "summary.csv": out / "summary.csv"}
    paths["summary.md"].write_text("\n".join(md))

    with open(paths["summary.csv"], "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["task", "condition", "scenario", "held_out"] + table.policies)
        for cell, values in zip(table.cells, body):
            writer.writerow([cell[0], cell[1], cell[2], int(_held_out(cell[0]))] + values[1:])
        for values in body[len(table.cells):]:
            writer.writerow([values[0], "", "", ""] + values[1:])

    paths["success_per_task.png"] = out / "success_per_task.png"
    paths["steps_per_task.png"] = out / "steps_per_task.png"
    labels = [_label(*cell) for cell in table.cells]
    rates = [[100 * table.stats[cell][p].rate for cell in table.cells] for p in table.policies]
    _bar_chart(paths["success_per_task.png"], labels, table.policies, rates, None,
               title="Success rate per task", ylabel="success rate (%)", ylim=(0, 100),
               value_format="{:.0f}%", trials=trials)
    means = [[table.stats[cell][p].mean_steps for cell in table.cells] for p in table.policies]
    stds = [[table.stats[cell][p].std_steps for cell in table.cells] for p in table.policies]
    _bar_chart(paths["steps_per_task.png"], labels, table.policies, means, stds,
               title="Mean steps per task (successful trials only; error bars: ±1 std)",
               ylabel="steps (semantic units)", ylim=None, value_format="{:.1f}", trials=None)
    return paths


def _bar_chart(path: Path, groups: list[str], series: list[str], values, errors, *, title: str,
               ylabel: str, ylim, value_format: str, trials) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n_groups, n_series = len(groups), len(series)
    width = max(6.4, 1.1 + n_groups * (0.35 + 0.32 * n_series))
    fig = Figure(figsize=(width, 4.6), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x = np.arange(n_groups)
    bar = 0.8 / max(n_series, 1)
    colors = [f"C{i % 10}" for i in range(n_series)]
    for i, name in enumerate(series):
        v = np.asarray(values[i], dtype=float)
        pos = x - 0.4 + bar * (i + 0.5)
        err = np.nan_to_num(np.asarray(errors[i], dtype=float)) if errors is not None else None
        bars = ax.bar(pos, np.nan_to_num(v), bar * 0.92, yerr=err, capsize=3 if err is not None else 0,
                      color=colors[i], label=name, error_kw={"elinewidth": 1})
        for b, value, e in zip(bars, v, err if err is not None else np.zeros(len(v))):
            text = "n/a" if math.isnan(value) else value_format.format(value)
            ax.annotate(text, (b.get_x() + b.get_width() / 2, b.get_height() + e), xytext=(0, 2),
                        textcoords="offset points", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x, groups, rotation=20 if n_groups > 4 else 0,
                  ha="right" if n_groups > 4 else "center")
    ax.set_xlabel("task")
    ax.set_ylabel(ylabel)
    per_cell = f" — {'/'.join(map(str, trials))} trials per bar" if trials else ""
    ax.set_title(title + per_cell)
    if ylim:
        ax.set_ylim(ylim[0], ylim[1] * 1.08)
    else:
        ax.set_ylim(bottom=0)
        top = ax.get_ylim()[1]
        ax.set_ylim(0, top * 1.08 if top > 0 else 1)
    ax.grid(axis="y", alpha=0.3)
    ax.set_axisbelow(True)
    ax.legend(title="policy", loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.savefig(path, bbox_inches="tight")


def summary(rows: list[dict], policies: list[str] | None = None) -> str:
    """A short text table for the terminal, with the throughput of this invocation
    when `rows` came from run_suite."""
    table = tabulate(rows, policies)
    header = ["task"] + table.policies
    body = _table_rows(table)
    widths = [max(len(r[i]) for r in [header] + body) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in [header] + body]
    lines.insert(1, "  ".join("-" * w for w in widths))
    errors = sum(t.errors for t in table.total.values())
    if errors:
        infrastructure = sum(t.infrastructure for t in table.total.values())
        lines.append(f"{errors} trial(s) not scored: they ended in an error ({infrastructure} by "
                     "the model server's failure); rerun them with --retry-errors")
    ran = getattr(rows, "ran", None)
    elapsed = getattr(rows, "elapsed_s", None)
    if ran is not None and elapsed is not None:
        reused = getattr(rows, "reused", 0)
        again = f" ({reused} reused from an earlier run)" if reused else ""
        if ran:
            rate = 60.0 * ran / elapsed if elapsed > 0 else math.inf
            lines.append(f"{ran} trials in {elapsed:.1f} s with {getattr(rows, 'workers', 1)} "
                         f"worker(s): {rate:.1f} trials/min{again}")
        else:
            lines.append(f"nothing to run: all {len(rows)} trials were already finished")
    return "\n".join(lines)
