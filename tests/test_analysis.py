"""`showharness analyze`: the linearized closed loop, the workspace reach and
the report, on the shipped scenarios and on broken copies of them."""

import dataclasses
import json

import numpy as np
import pytest

from showharness_drake.analysis.criteria import Criteria
from showharness_drake.analysis.stability import check_stability
from showharness_drake.cli import main
from showharness_drake.paths import DIAGRAMS_DIR, MODELS_DIR
from showharness_drake.scenario import load_scenario
from scenario_texts import packaged_text


def _with_controller(scenario, **changes):
    """A copy whose first arm's controller has `changes`, unvalidated (the
    loader would refuse a negative damping ratio)."""
    arm = scenario.arms[0]
    arm = dataclasses.replace(arm, controller=dataclasses.replace(arm.controller, **changes))
    return dataclasses.replace(scenario, arms=[arm] + scenario.arms[1:])


def test_shipped_franka_is_stable_at_home_with_the_designed_task_space_modes():
    scenario = load_scenario("franka_sim")
    result = check_stability(scenario, scenario.arms[0], Criteria(), grid=0)
    (home,) = result.points
    assert result.passed, home.failures
    assert home.equilibrium_residual < 1e-9
    assert len(home.eigenvalues) == 14
    # The impedance is designed as omega = 22 rad/s, zeta = 1 in every direction.
    np.testing.assert_allclose(home.task_frequencies, 22.0, rtol=0.01)
    assert min(home.task_damping_ratios) > 0.9
    assert all(e.real < 0 for e in home.eigenvalues)


def test_negative_damping_is_reported_unstable():
    scenario = _with_controller(load_scenario("franka_sim"), damping_ratio=-0.3)
    result = check_stability(scenario, scenario.arms[0], Criteria(), grid=0)
    assert not result.passed
    (home,) = result.points
    assert max(e.real for e in home.eigenvalues) > 0
    assert any(f.startswith("unstable") for f in home.failures)
    assert result.verdict().startswith("FAIL")


def test_piper_joint_pd_loop_is_stable_and_says_what_it_leaves_out():
    scenario = load_scenario("piper_sim")
    result = check_stability(scenario, scenario.arms[0], Criteria(), grid=0)
    assert result.passed, result.points[0].failures
    assert len(result.points[0].eigenvalues) == 12
    assert any("DifferentialInverseKinematicsIntegrator" in item for item in result.omitted)
    # Softer joint gains: the slowest decay drops with kp, and the check sees it.
    soft = _with_controller(scenario, joint_kp=[3.0] * 6, joint_kd=[0.1] * 6)
    soft_result = check_stability(soft, soft.arms[0], Criteria(), grid=0)
    assert soft_result.points[0].decay_rate < result.points[0].decay_rate


def test_under_damped_scenario_fails_the_command_with_a_report(tmp_path):
    text = packaged_text("franka_sim")
    assert "    damping_ratio: 1.0\n" in text
    path = tmp_path / "franka_underdamped.yaml"
    path.write_text(text.replace("    damping_ratio: 1.0\n", "    damping_ratio: 0.02\n"))
    out = tmp_path / "report"
    rc = main(["analyze", "--scenario", str(path), "--checks", "stability",
               "--stability-grid", "0", "--out", str(out)])
    assert rc == 1
    report = json.loads((out / "report.json").read_text())
    assert report["passed"] is False
    (stability,) = report["results"]
    assert any("under-damped" in f for f in stability["points"][0]["failures"])
    assert "FAIL stability" in (out / "report.md").read_text()
    assert (out / "stability_franka.png").stat().st_size > 0


def test_shipped_franka_passes_the_command_at_home(tmp_path, capsys):
    out = tmp_path / "report"
    rc = main(["analyze", "--scenario", "franka_sim", "--checks", "stability",
               "--stability-grid", "0", "--out", str(out)])
    assert rc == 0
    assert "PASS stability [franka, cartesian_impedance]" in capsys.readouterr().out
    assert json.loads((out / "report.json").read_text())["passed"] is True


@pytest.mark.parametrize("argv, field", [
    (["--checks", "stability,bogus"], "--checks"),
    (["--checks", ","], "--checks"),
    (["--reach-stride", "0"], "--reach-stride"),
    (["--arm", "nope"], "--arm"),
    (["--min-damping-ratio", "2"], "--min-damping-ratio"),
])
def test_bad_input_exits_2_naming_the_flag(tmp_path, capsys, argv, field):
    out = tmp_path / "report"
    rc = main(["analyze", "--scenario", "franka_sim", "--out", str(out)] + argv)
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and field in err
    assert not out.exists()


def test_a_box_past_the_pipers_reach_lists_the_unreached_cells_and_a_tighter_box(tmp_path):
    text = packaged_text("piper_sim")
    assert "      max: [0.76, 0.32, 0.24]\n" in text
    # The packaged Piper's safety envelope refuses a wider box at load
    # (safety_envelope.py), so the box goes on a copy of its model that has none.
    model = tmp_path / "piper.sdf"
    model.write_text((MODELS_DIR / "agilex" / "piper.sdf").read_text())
    (tmp_path / "meshes").symlink_to(MODELS_DIR / "agilex" / "meshes")
    text = text.replace("package://showharness_models/agilex/piper.sdf", str(model))
    path = tmp_path / "piper_big_box.yaml"
    path.write_text(text.replace("      max: [0.76, 0.32, 0.24]\n", "      max: [1.20, 0.32, 0.24]\n"))
    out = tmp_path / "report"
    rc = main(["analyze", "--scenario", str(path), "--checks", "reach", "--reach-stride", "6",
               "--out", str(out)])
    assert rc == 1
    (reach,) = json.loads((out / "report.json").read_text())["results"]
    assert reach["passed"] is False
    unreached = [c["position"] for c in reach["cells"] if not c["reached"]]
    reached = [c["position"] for c in reach["cells"] if c["reached"]]
    assert unreached and reached
    # The Piper's base is at x = 0.30 and it reaches about 0.65 m: the far end is out.
    assert min(p[0] for p in unreached if p[0] > 0.5) > 0.8
    assert all(p[0] < 1.0 for p in reached)
    box = reach["suggested_box"]
    assert box["max"][0] < 1.0 and box["cells"] < len(reach["cells"])
    report = (out / "report.md").read_text()
    assert "unreached" in report and "suggested box" in report
    heights = sorted(out.glob("reach_piper_z*cm.png"))
    assert len(heights) == reach["shape"][2] == 2


def test_the_shipped_franka_box_is_reached_and_its_weak_cells_are_far_out():
    from showharness_drake.analysis.reachability import check_reach
    scenario = load_scenario("franka_sim")
    result = check_reach(scenario, scenario.arms[0], Criteria(), stride=6)
    assert result.passed and result.reachable_fraction == 1.0
    weak = [c for c in result.cells if not result.usable(c)]
    # Near the outstretched-arm singularity: far from the base and high.
    assert weak and all(c.position[0] > 0.55 for c in weak)
    strict = check_reach(scenario, scenario.arms[0], Criteria(min_usable_fraction=1.0), stride=6)
    assert not strict.passed


def test_the_suggested_box_is_the_largest_clean_one():
    from showharness_drake.analysis.reachability import _largest_clean_box
    usable = np.ones((4, 3, 2), bool)
    usable[3, 0, 1] = False          # one bad corner: drop its x slab (cells 3*2*3 = 18)
    axes = [np.arange(4) * 0.1, np.arange(3) * 0.1, np.arange(2) * 0.1]
    box = _largest_clean_box(usable, axes)
    assert box["cells"] == 18 and box["max"][0] == pytest.approx(0.2)
    assert _largest_clean_box(np.zeros((2, 2, 2), bool), axes) is None


def test_the_linear_2cm_step_matches_the_simulation_at_home():
    """Stated tolerance: the linear model within 10% of the step (2 mm) of the
    nonlinear loop at every sample, for every MV and ROTATE unit from home."""
    from showharness_drake.analysis.unit_response import check_units
    scenario = load_scenario("franka_sim")
    result = check_units(scenario, scenario.arms[0], Criteria())
    assert result.passed, result.verdict()
    moves = [u for u in result.units if u.kind == "translation"]
    assert len(moves) == 6
    for u in moves:
        assert u.model_mismatch <= 0.1
        assert abs(u.final - 0.02) <= 0.002 and abs(u.linear_final - 0.02) <= 0.002
        assert u.settle_time <= 0.6 and abs(u.settle_time - u.linear_settle_time) <= 0.05
        assert u.off_axis <= 0.003
    # The comparison can fail: a 1% tolerance is tighter than the linearization error.
    strict = check_units(scenario, scenario.arms[0], Criteria(max_model_mismatch=0.001))
    assert not strict.passed


def test_the_pipers_linear_model_follows_its_loop_and_with_the_ik_ramp_the_whole_stack(tmp_path):
    out = tmp_path / "report"
    rc = main(["analyze", "--scenario", "piper_sim", "--checks", "unit_response",
               "--out", str(out)])
    (units,) = json.loads((out / "report.json").read_text())["results"]
    assert rc == 0 and units["passed"]
    for u in units["units"]:
        # Against its own loop (targets jump to the IK solution), read
        # through the exact kinematics, the linear model holds; driven by the
        # IK stage's ramp it follows the station's whole stack.
        assert u["model_mismatch"] <= 0.1 and u["stack_mismatch"] <= 0.02, u["unit"]
        # ... which the step alone does not: the ramp is what the stack does.
        assert len(u["along_ramped"]) == len(u["along"])
        jump_vs_stack = np.max(np.abs(np.subtract(u["along_linear"], u["along"]))) / u["step"]
        assert jump_vs_stack > 0.3, u["unit"]
        assert u["failures"] == []
    turn = next(u for u in units["units"] if u["unit"] == "ROTATE_CCW(x)")
    assert abs(turn["final"] - 15.0) <= 1.5
    assert (out / "unit_response_piper.png").stat().st_size > 0


def test_the_gripper_opens_within_budget_and_holds_at_its_force_limit():
    from showharness_drake.analysis.gripper import check_gripper
    scenario = load_scenario("franka_sim")
    arm = scenario.arms[0]
    result = check_gripper(scenario, arm, Criteria())
    assert result.passed, result.failures
    assert abs(result.final_open_width - arm.embodiment.gripper_open_width) < 0.001
    assert abs(result.held_width - result.sphere_diameter) < 0.005
    assert result.held_force == pytest.approx(arm.gripper.force_limit, rel=0.1)
    # The held force follows the limit: a third of it holds a third as hard.
    weaker = dataclasses.replace(arm, gripper=dataclasses.replace(arm.gripper, force_limit=10.0))
    weak = check_gripper(dataclasses.replace(scenario, arms=[weaker]), weaker, Criteria())
    assert weak.held_force == pytest.approx(10.0, rel=0.1)


def test_a_sluggish_gripper_fails_the_command(tmp_path):
    text = packaged_text("franka_sim")
    path = tmp_path / "franka_slow_gripper.yaml"
    path.write_text(text.replace("    kd: 10.0\n", "    kd: 3000.0\n"))
    out = tmp_path / "report"
    rc = main(["analyze", "--scenario", str(path), "--checks", "gripper", "--out", str(out)])
    assert rc == 1
    (gripper,) = json.loads((out / "report.json").read_text())["results"]
    assert any("gripper budget" in f for f in gripper["failures"])
    assert (out / "gripper_franka.png").stat().st_size > 0


def test_operating_points_cover_the_box_and_the_tilt_range():
    from pydrake.math import RigidTransform, RotationMatrix

    from showharness_drake.analysis.operating_points import grid_points
    embodiment = load_scenario("piper_sim").embodiment
    X_home = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.44, 0.0, 0.18])
    points = grid_points(embodiment, X_home, 2)
    assert len(points) == 1 + 8 + 8
    tilts = sorted({round(abs(np.degrees(
        (p.X.rotation().inverse() @ X_home.rotation()).ToAngleAxis().angle())), 6)
        for p in points})
    assert tilts == [0.0, embodiment.max_tilt_deg / 2, embodiment.max_tilt_deg]
    box = np.array([p.X.translation() for p in points[9:]])
    assert (box.min(axis=0) > np.array(embodiment.workspace.min)).all()
    assert (box.max(axis=0) < np.array(embodiment.workspace.max)).all()
    assert box[:, 2].min() > embodiment.table_floor


def test_a_scenario_sets_its_own_criteria_and_a_flag_overrides_them(tmp_path):
    text = (DIAGRAMS_DIR / "franka_sim.yaml").read_text()
    path = tmp_path / "franka_strict.yaml"
    # The Panda's null-space mode has zeta = 0.74 at home: 0.8 fails it.
    path.write_text(text + "\nanalysis:\n  min_damping_ratio: 0.8\n")
    argv = ["analyze", "--scenario", str(path), "--checks", "stability", "--stability-grid", "0"]
    assert main(argv + ["--out", str(tmp_path / "a")]) == 1
    report = json.loads((tmp_path / "a" / "report.json").read_text())
    assert report["criteria"]["min_damping_ratio"] == 0.8
    assert main(argv + ["--out", str(tmp_path / "b"), "--min-damping-ratio", "0.7"]) == 0


def test_a_bad_criterion_in_the_scenario_is_refused_with_its_path(tmp_path, capsys):
    text = (DIAGRAMS_DIR / "franka_sim.yaml").read_text()
    path = tmp_path / "franka_bad.yaml"
    path.write_text(text + "\nanalysis:\n  min_damping_ratio: 2.0\n")
    assert main(["analyze", "--scenario", str(path), "--out", str(tmp_path / "r")]) == 2
    assert "scenario.analysis.min_damping_ratio" in capsys.readouterr().err


def test_a_cell_the_piper_reaches_only_through_itself_is_called_self_collision():
    from showharness_drake.analysis.reachability import _Solver
    scenario = load_scenario("piper_sim")
    solver = _Solver(scenario, scenario.arms[0])
    # Right in front of the base, at the table: the wrist would sink into
    # the base's column (outside the shipped box, which starts at x = 0.40).
    p = np.array([0.32, 0.0, 0.02])
    through = solver.solve(p, solver.home, collision=False)
    assert through is not None and not solver.clear(through)
    a, b, _ = solver.collision.closest_pair(solver.root_context, through, solver.collision.margin)
    assert "piper_link0" in (a, b)
    assert solver.reach(p, [solver.home]) == "self-collision"
    # Farther out the arm is clear of itself.
    assert not isinstance(solver.reach(np.array([0.56, 0.0, 0.10]), [solver.home]), str)
