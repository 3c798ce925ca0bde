"""The analysis report: report.json (every number), report.md (the tables a
person reads) and PNG plots, one set per check and arm."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from showharness_drake.analysis.gripper import GripperResult
from showharness_drake.analysis.reachability import ReachResult
from showharness_drake.analysis.stability import StabilityResult
from showharness_drake.analysis.unit_response import UnitResult


def _jsonable(value):
    if isinstance(value, complex):
        return [value.real, value.imag]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, (np.floating, np.integer)):
        return _jsonable(value.item())
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def write_report(scenario_path: str, results: list, criteria, out: Path,
                 not_run: list[str]) -> dict[str, Path]:
    import matplotlib
    matplotlib.use("Agg")
    out.mkdir(parents=True, exist_ok=True)
    plots: dict[str, list[Path]] = {}
    for result in results:
        plots[_key(result)] = _PLOTTERS[type(result)](result, out)
    body = {"scenario": scenario_path, "criteria": dataclasses.asdict(criteria),
            "passed": all(r.passed for r in results), "checks_not_run": not_run,
            "results": [dict(check=_check(r), passed=r.passed, verdict=r.verdict(),
                             plots=[p.name for p in plots[_key(r)]],
                             **dataclasses.asdict(r)) for r in results]}
    json_path = out / "report.json"
    json_path.write_text(json.dumps(_jsonable(body), indent=1) + "\n")
    lines = [f"# Controller and workspace analysis: `{scenario_path}`", "",
             "Written by `showharness analyze`; every number is in report.json.", "",
             "## Verdicts", ""]
    lines += [f"- {r.verdict()}" for r in results]
    if not_run:
        lines += ["", "Not asked for (--checks): " + ", ".join(not_run)]
    lines += ["", "## Criteria", "", "| criterion | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in dataclasses.asdict(criteria).items()]
    for result in results:
        lines += [""] + _RENDERERS[type(result)](result)
        lines += [f"![{p.stem}]({p.name})" for p in plots[_key(result)]]
    md_path = out / "report.md"
    md_path.write_text("\n".join(lines) + "\n")
    return {"report.json": json_path, "report.md": md_path}


def _check(result) -> str:
    return _NAMES[type(result)]


def _key(result) -> str:
    return f"{_check(result)}_{result.arm}"


# -- stability ---------------------------------------------------------------------------

def _stability_md(result: StabilityResult) -> list[str]:
    lines = [f"## Stability: arm `{result.arm}` ({result.controller})", "",
             f"Linear model: {result.model}.", "",
             "Not in the model: " + "; ".join(result.omitted) + ".", "",
             "Design: " + ", ".join(f"{k} = {_short(v)}" for k, v in result.design.items()), "",
             "| point | eigenvalues | slowest decay (1/s) | worst damping ratio | "
             "task-space omega (rad/s) | task-space zeta | equilibrium residual max(xdot) | verdict |",
             "|---|---|---|---|---|---|---|---|"]
    for p in result.points:
        if not p.reached:
            lines.append(f"| {p.name} | no joint solution holds the tool here | | | | | | skipped |")
            continue
        omega = _span(p.task_frequencies)
        zeta = _span(p.task_damping_ratios)
        verdict = "pass" if p.passed else "FAIL: " + "; ".join(p.failures)
        lines.append(f"| {p.name} | {len(p.eigenvalues)} | {p.decay_rate:.2f} | "
                     f"{p.worst_damping_ratio:.3f} | {omega} | {zeta} | "
                     f"{p.equilibrium_residual:.1e} | {verdict} |")
    reached = [p for p in result.points if p.reached]
    if reached:
        weakest = min(reached, key=lambda p: p.worst_damping_ratio)
        lines += ["", f"Weakest point: {weakest.name}, damping ratio "
                      f"{weakest.worst_damping_ratio:.3f} (mode "
                      f"{_weakest_mode(weakest)})."]
    lines.append(f"\n{result.seconds:.1f} s.")
    return lines


def _weakest_mode(point) -> str:
    values = np.array(point.eigenvalues)
    magnitude = np.abs(values)
    ratio = -values.real / np.maximum(magnitude, 1e-12)
    k = int(np.argmin(ratio))
    return f"lambda = {values[k].real:.2f} {values[k].imag:+.2f}j, |lambda| = {magnitude[k]:.2f} rad/s"


def _span(values) -> str:
    if not values:
        return "-"
    values = np.asarray(values, float)
    return f"{np.nanmin(values):.2f}..{np.nanmax(values):.2f}"


def _short(value) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(f"{v:.3g}" for v in value) + "]"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _stability_plots(result: StabilityResult, out: Path) -> list[Path]:
    import matplotlib.pyplot as plt
    reached = [p for p in result.points if p.reached]
    if not reached:
        return []
    fig, (ax_poles, ax_zeta) = plt.subplots(1, 2, figsize=(11, 4.2))
    for p in reached:
        values = np.array(p.eigenvalues)
        home = p.name == "home"
        ax_poles.scatter(values.real, values.imag, s=28 if home else 10,
                         marker="x" if home else "o", color="C3" if home else "C0",
                         alpha=1.0 if home else 0.4, label="home" if home else None)
    ax_poles.axvline(0, color="k", lw=0.8)
    ax_poles.set_xlabel("Re(lambda) (1/s)")
    ax_poles.set_ylabel("Im(lambda) (rad/s)")
    ax_poles.set_title(f"{result.arm}: closed-loop poles at {len(reached)} points")
    ax_poles.legend(loc="best")
    names = [p.name for p in reached]
    ax_zeta.barh(range(len(reached)), [p.worst_damping_ratio for p in reached],
                 color=["C0" if p.passed else "C3" for p in reached])
    ax_zeta.set_yticks(range(len(reached)), names, fontsize=6)
    ax_zeta.set_xlabel("worst damping ratio")
    ax_zeta.set_title("worst mode per point (red: fails)")
    return [_save(fig, out / f"stability_{result.arm}.png", dpi=110)]


def _save(fig, path: Path, dpi: int) -> Path:
    import matplotlib.pyplot as plt
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


# -- reach -------------------------------------------------------------------------------

def _reach_md(result: ReachResult) -> list[str]:
    spacing = result.stride * result.fine_step
    lattice = "the fine step" if result.stride == 1 else (
        f"one point in {result.stride} per axis of the fine-step ({100 * result.fine_step:.0f} "
        f"cm) lattice (--reach-stride 1 for all of it)")
    lines = [f"## Reach: arm `{result.arm}`", "",
             f"Box min {_vec(result.box_min)} max {_vec(result.box_max)} m (floor raised to the "
             f"table floor), lattice {' x '.join(map(str, result.shape))} = {len(result.cells)} "
             f"cells at {100 * spacing:.0f} cm from the box's min corner: {lattice}. IK: joint limits, position within "
             f"1 mm, approach axis within {result.max_tilt_deg:g} deg of its home direction, "
             "no self-collision (2 mm between the arm's non-adjacent bodies), pulled toward "
             "the home orientation. The arm alone: no table, objects or second arm.", "",
             f"- reached: {100 * result.reachable_fraction:.1f}% (criterion "
             f"{100 * result.criteria['min_reachable_fraction']:.0f}%); usable (reached, "
             f"smallest singular value >= {result.criteria['min_singular_value']}): "
             f"{100 * result.usable_fraction:.1f}% (criterion "
             f"{100 * result.criteria['min_usable_fraction']:.0f}%)"]
    reached = [c for c in result.cells if c.reached]
    if reached:
        margins = np.array([c.joint_margin_deg for c in reached])
        sigmas = np.array([c.min_singular_value for c in reached])
        tilts = np.array([c.tilt_deg for c in reached])
        lines += [f"- joint-limit margin (deg): min {margins.min():.1f}, median "
                  f"{np.median(margins):.1f}; cells under "
                  f"{result.criteria['min_joint_margin_deg']:g} deg: "
                  f"{int((margins < result.criteria['min_joint_margin_deg']).sum())} "
                  f"({_tightest(result)})",
                  f"- smallest singular value of the tool Jacobian: min {sigmas.min():.4f}, "
                  f"median {np.median(sigmas):.3f}",
                  f"- tilt needed (deg): max {tilts.max():.1f}, cells tilted over 1 deg: "
                  f"{int((tilts > 1).sum())}"]
    box = result.suggested_box
    if box and box["cells"] < len(result.cells):
        lines.append(f"- suggested box (largest with every cell usable, {box['cells']} cells): "
                     f"min {_vec(box['min'])} max {_vec(box['max'])}")
    elif not box:
        lines.append("- no cell is usable: no box to suggest")
    weak = [c for c in result.cells if not result.usable(c)]
    if weak:
        lines += ["", "| cell (m) | problem | joint margin (deg) | smallest singular value |",
                  "|---|---|---|---|"]
        for c in weak[:60]:
            problem = f"unreached: {c.reason}" if not c.reached else "near a singularity"
            margin = f"{c.joint_margin_deg:.1f} ({c.tightest_joint})" if c.reached else ""
            sigma = f"{c.min_singular_value:.4f}" if c.reached else ""
            lines.append(f"| {_vec(c.position)} | {problem} | {margin} | {sigma} |")
        if len(weak) > 60:
            lines.append(f"| ... {len(weak) - 60} more in report.json | | | |")
    lines.append(f"\n{result.seconds:.1f} s.")
    return lines


def _tightest(result: ReachResult) -> str:
    from collections import Counter
    counts = Counter(c.tightest_joint for c in result.cells
                     if c.reached and c.joint_margin_deg < result.criteria["min_joint_margin_deg"])
    return ", ".join(f"{joint}: {n}" for joint, n in counts.most_common()) or "none"


def _vec(values) -> str:
    return "[" + ", ".join(f"{v:.2f}" for v in values) + "]"


def _reach_plots(result: ReachResult, out: Path) -> list[Path]:
    """One heat map per lattice height: the smallest singular value per cell,
    unreached cells crossed, the suggested box outlined."""
    import matplotlib.pyplot as plt
    nx, ny, nz = result.shape
    sigma = np.full((nx, ny, nz), np.nan)
    reached = np.zeros((nx, ny, nz), bool)
    for c in result.cells:
        reached[tuple(c.index)] = c.reached
        if c.reached:
            sigma[tuple(c.index)] = c.min_singular_value
    spacing = result.stride * result.fine_step
    xs = result.box_min[0] + spacing * np.arange(nx)
    ys = result.box_min[1] + spacing * np.arange(ny)
    zs = result.box_min[2] + spacing * np.arange(nz)
    top = np.nanmax(sigma) if np.isfinite(sigma).any() else 1.0
    paths = []
    for k, z in enumerate(zs):
        fig, ax = plt.subplots(figsize=(5.2, 4.2))
        extent = (ys[0] - spacing / 2, ys[-1] + spacing / 2, xs[0] - spacing / 2, xs[-1] + spacing / 2)
        image = ax.imshow(sigma[:, :, k], origin="lower", extent=extent, cmap="viridis",
                          vmin=0, vmax=top, aspect="equal")
        bad = np.argwhere(~reached[:, :, k])
        if len(bad):
            ax.scatter(ys[bad[:, 1]], xs[bad[:, 0]], marker="x", color="red", s=30,
                       label="unreached")
            ax.legend(loc="upper right", fontsize=7)
        weak = np.argwhere(reached[:, :, k] & (sigma[:, :, k] < result.criteria["min_singular_value"]))
        if len(weak):
            ax.scatter(ys[weak[:, 1]], xs[weak[:, 0]], marker="o", facecolors="none",
                       edgecolors="orange", s=40)
        box = result.suggested_box
        if box and box["min"][2] - 1e-9 <= z <= box["max"][2] + 1e-9:
            ax.add_patch(plt.Rectangle((box["min"][1] - spacing / 2, box["min"][0] - spacing / 2),
                                       box["max"][1] - box["min"][1] + spacing,
                                       box["max"][0] - box["min"][0] + spacing,
                                       fill=False, edgecolor="white", lw=1.5, ls="--"))
        ax.set_xlabel("y (m)")
        ax.set_ylabel("x (m)")
        ax.set_title(f"{result.arm}: z = {z:.2f} m (orange: near a singularity)", fontsize=9)
        fig.colorbar(image, ax=ax, label="smallest singular value of J")
        paths.append(_save(fig, out / f"reach_{result.arm}_z{round(z * 100):03d}cm.png", dpi=90))
    return paths


# -- unit response -----------------------------------------------------------------------

def _units_md(result: UnitResult) -> list[str]:
    tol = result.tolerances
    lines = [f"## Unit response: arm `{result.arm}` ({result.controller})", "",
             f"Each unit commanded once from home, simulated {result.duration:g} s (the move "
             f"budget). Settled: within {1000 * tol['position_tolerance']:g} mm and "
             f"{tol['rotation_tolerance_deg']:g} deg of the target and staying there (the "
             "decision's tolerances). Linear: the stability check's model at home, from the old "
             "equilibrium toward the new one; 'vs loop' compares it with the same loop "
             "simulated (the criterion), 'vs stack' with the whole controller stack: for the "
             "per-unit IK (IkJointTargets) the linear model driven by the IK stage's ramp of the "
             "joint targets; for the diff-IK integrator, which it leaves out, the step.", "",
             "| unit | moved | off-axis (mm) | other-axis rotation (deg) | overshoot | settle (s) | "
             "linear: moved / overshoot / settle | vs loop | vs stack | verdict |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for u in result.units:
        word = "cm" if u.kind == "translation" else "deg"
        scale = 100.0 if u.kind == "translation" else 1.0
        linear = (f"{scale * u.linear_final:.2f} / {100 * u.linear_overshoot:.1f}% / "
                  f"{u.linear_settle_time:.3f}" if u.along_linear else "none")
        verdict = "pass" if u.passed else "FAIL: " + "; ".join(u.failures)
        lines.append(f"| {u.unit} | {scale * u.final:.2f} {word} | {1000 * u.off_axis:.2f} | "
                     f"{u.rotation_off_axis_deg:.2f} | {100 * u.overshoot:.1f}% | "
                     f"{u.settle_time:.3f} | {linear} | {100 * u.model_mismatch:.1f}% | "
                     f"{100 * u.stack_mismatch:.1f}% | {verdict} |")
    lines.append(f"\n{result.seconds:.1f} s.")
    return lines


def _units_plots(result: UnitResult, out: Path) -> list[Path]:
    import matplotlib.pyplot as plt
    count = len(result.units)
    cols = 6
    rows = (count + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.3 * rows), squeeze=False)
    for ax, u in zip(axes.ravel(), result.units):
        scale = 100.0 if u.kind == "translation" else 1.0
        ax.plot(u.times, scale * np.array(u.along), label="simulated (stack)")
        if u.along_linear:
            ax.plot(u.times, scale * np.array(u.along_linear), "--", label="linear, step")
        if u.along_ramped:
            ax.plot(u.times, scale * np.array(u.along_ramped), ":", label="linear, IK ramp")
        ax.axhline(scale * u.step, color="k", lw=0.6)
        ax.set_xlim(0, min(u.times[-1], 0.8))
        ax.set_title(u.unit + ("" if u.passed else " (fails)"), fontsize=8,
                     color="k" if u.passed else "C3")
        ax.set_xlabel("s", fontsize=7)
        ax.set_ylabel("cm" if u.kind == "translation" else "deg", fontsize=7)
        ax.tick_params(labelsize=6)
    for ax in axes.ravel()[count:]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=6)
    fig.suptitle(f"{result.arm}: one unit from home, along the unit", fontsize=9)
    return [_save(fig, out / f"unit_response_{result.arm}.png", dpi=100)]


# -- gripper -------------------------------------------------------------------------------

def _gripper_md(result: GripperResult) -> list[str]:
    return [f"## Gripper: arm `{result.arm}`", "",
            "The station's finger servo (the discrete plant's implicit PD on the coupled "
            "fingers, saturated at the force limit), arm welded at home.", "",
            "| run | result |", "|---|---|",
            f"| open from closed (empty hand) | {100 * result.final_open_width:.2f} cm of "
            f"{100 * result.open_width:.2f} cm, within 1 mm from {result.open_settle_time:.2f} s, "
            f"overshoot {100 * result.overshoot:.1f}% |",
            f"| close on a {100 * result.sphere_diameter:.1f} cm sphere | stops at "
            f"{100 * result.held_width:.2f} cm, presses {result.held_force:.1f} N per finger "
            f"(force limit {result.force_limit:g} N) |",
            "", "pass" if result.passed else "FAIL: " + "; ".join(result.failures),
            f"\n{result.seconds:.1f} s."]


def _gripper_plots(result: GripperResult, out: Path) -> list[Path]:
    import matplotlib.pyplot as plt
    fig, (ax_w, ax_f) = plt.subplots(1, 2, figsize=(9, 3.2))
    ax_w.plot(result.times, 100 * np.array(result.open_widths), label="opening, empty")
    ax_w.plot(result.times, 100 * np.array(result.close_widths), label="closing on the sphere")
    ax_w.axhline(100 * result.sphere_diameter, color="k", lw=0.6, ls="--")
    ax_w.set_xlabel("s")
    ax_w.set_ylabel("width (cm)")
    ax_w.legend(fontsize=7)
    ax_f.plot(result.times, result.close_forces)
    ax_f.axhline(result.force_limit, color="C3", lw=0.8, label="force limit")
    ax_f.set_xlabel("s")
    ax_f.set_ylabel("force per finger (N)")
    ax_f.legend(fontsize=7)
    fig.suptitle(f"{result.arm}: gripper", fontsize=9)
    return [_save(fig, out / f"gripper_{result.arm}.png", dpi=100)]


_NAMES = {StabilityResult: "stability", ReachResult: "reach", UnitResult: "unit_response",
          GripperResult: "gripper"}
_RENDERERS = {StabilityResult: _stability_md, ReachResult: _reach_md, UnitResult: _units_md,
              GripperResult: _gripper_md}
_PLOTTERS = {StabilityResult: _stability_plots, ReachResult: _reach_plots,
             UnitResult: _units_plots, GripperResult: _gripper_plots}
