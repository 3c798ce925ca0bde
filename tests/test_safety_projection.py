"""One safety projection for simulation and hardware (station/safety_projection.py,
showharness_drake/safety_envelope.py): the same reach check, with the arm's
self-collision model, on a real arm's driver and harness as in simulation, and
the same box, which a hardware scenario may only narrow.

The arms are the CAN-level Piper double (showharness_drake/station/hardware/doubles/piper_can.py) behind the
real piper_sdk on python-can's virtual bus; every joint target the double
received is measured on the arm's collision model."""

from __future__ import annotations

import itertools
import random
import re
import time

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from showharness_drake.station.hardware.doubles.piper_can import PiperCanDouble
from test_hardware_piper import Rig, _on_doubles, wait_until
from showharness_drake import cli
from showharness_drake.config_errors import ConfigError, load_typed
from showharness_drake.data.episodes import read_episode
from showharness_drake.paths import DIAGRAMS_DIR
from showharness_drake.safety_envelope import SafetyEnvelope, envelope_path
from config_helpers import load_scenario_text
from showharness_drake.scenario import load_scenario
from showharness_drake.station.arm_models import make_collision_model
from showharness_drake.station.hardware.drivers import SetpointRefused
from showharness_drake.station.safety_projection import arm_unit_motion
from scenario_texts import packaged_text

# The units of the reliability probe's finding: forward to the box's near
# face (x = 0.40), then a tilt that the arm takes only with the hand in link1.
ISSUE_UNITS = ["MV_FWD@coarse", "ROTATE_CW:y", "DONE"]


def _nearest_approach(scenario, arm, targets) -> tuple[float, tuple]:
    """The smallest distance between two of the arm's candidate bodies over
    every joint target (rad, the SDK's joint order = the scenario's), on the
    arm's collision model; negative: inside each other."""
    model = make_collision_model(scenario, arm)
    context = model.diagram.CreateDefaultContext()
    index = [model.plant.GetJointByName(j).position_start() for j in arm.arm_joints]
    nearest = (np.inf, ())
    for q in targets:
        q_plant = np.empty(len(index))
        q_plant[index] = q
        pair = model.closest_pair(context, q_plant, 0.05)
        if pair is not None and pair[2] < nearest[0]:
            nearest = (pair[2], pair[:2])
    return nearest


def _run_on_doubles(name: str, tmp_path, tokens):
    path, scenario, doubles = _on_doubles(name, tmp_path)
    out = tmp_path / "episode"
    try:
        code = cli.main(["run", "--scenario", str(path), "--policy", "scripted", "--tokens",
                         *tokens, "--yes", "--out", str(out)])
        for double in doubles.values():
            assert wait_until(lambda: not double.enabled, 1.0)   # closed: nothing more streams
    finally:
        for double in doubles.values():
            double.close()
    assert code == 0
    rows = read_episode(out).steps
    return scenario, doubles, rows


@pytest.mark.parametrize("name", ["piper_hardware", "agilex_dual_hardware"])
def test_the_issue_units_are_blocked_for_self_collision_and_no_target_enters_link1(name, tmp_path):
    scenario, doubles, rows = _run_on_doubles(name, tmp_path, ISSUE_UNITS)
    for arm in scenario.arms:
        forward, rotate, _ = [r for r in rows if r["arm"] == arm.name]
        assert forward["status"] == "ok" and rotate["token"] == "ROTATE_CW:y", arm.name
        assert rotate["status"] == "blocked", arm.name
        assert re.search(r"self-collision: .*piper_link1 inside piper_hand", rotate["reason"]), rotate["reason"]
        targets = [q for _, q in doubles[arm.name].joint_targets]
        assert len(targets) > 50, arm.name       # it streamed: the forward unit moved the arm
        distance, pair = _nearest_approach(scenario, arm, targets)
        assert distance > 0, f"{arm.name}: a target put {pair} {-1000 * distance:.1f} mm inside each other"


def test_the_driver_refuses_a_self_colliding_setpoint_on_its_own(tmp_path):
    """Below the harness: a setpoint the arm takes only through itself is
    refused by the Piper driver's own IK, and the double gets no target for it."""
    rig = Rig("piper_hardware").start()
    try:
        driver, double = rig.drivers["piper"], rig.doubles["piper"]
        arm = rig.scenario.arms[0]
        X_home = driver.read().X_WT
        X_near = RigidTransform(X_home.rotation(), X_home.translation() + [-0.04, 0.0, 0.0])
        driver.command_pose(X_near)
        assert wait_until(lambda: np.linalg.norm(driver.read().X_WT.translation()
                                                 - X_near.translation()) < 1e-3, 3.0)
        time.sleep(0.1)
        # The tool tilted 15 deg about world y each way at x = 0.40: the one the
        # shared reach check calls a self-collision is the one to send.
        check = arm_unit_motion(rig.scenario, arm).ik
        q_now = driver.read().q
        tilted = [RigidTransform(RotationMatrix.MakeYRotation(np.radians(a)) @ X_near.rotation(),
                                 X_near.translation()) for a in (15.0, -15.0)]
        colliding = [X for X in tilted if "self-collision" in check.check(X, q_now).reason]
        assert colliding, "neither tilt collides: the case is gone from the model"
        sent_before = len(double.joint_targets)
        q_before = double.q
        with pytest.raises(SetpointRefused, match="self-collision"):
            driver.command_pose(colliding[0])
        time.sleep(0.2)
        assert np.allclose(double.q, q_before, atol=1e-4)          # held where it was
        later = [q for _, q in list(double.joint_targets)[sent_before:]]
        assert np.allclose(later, q_before, atol=1e-4)
    finally:
        rig.close()


# Units about the box's near face, where a tilted hand meets the base's link1.
NEAR_BASE_UNITS = ([f"{u}@fine" for u in ("MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP", "MV_DOWN")]
                   + [f"{r}:{a}" for r, a in itertools.product(("ROTATE_CW", "ROTATE_CCW"), "xyz")])


@pytest.mark.parametrize("seed", [1, 3])
def test_no_streamed_target_of_random_units_is_in_self_collision(seed, tmp_path):
    """Random units from the box's near face (the hand tilting toward the
    base, where it meets link1, weighted up): whatever is blocked, every joint
    target the double received keeps the arm out of itself."""
    rng = random.Random(seed)
    weights = [3 if u.startswith("ROTATE_CW:y") or u.startswith("MV_FWD") else 1
               for u in NEAR_BASE_UNITS]
    tokens = ["MV_FWD@coarse"] + rng.choices(NEAR_BASE_UNITS, weights, k=10) + ["DONE"]
    scenario, doubles, rows = _run_on_doubles("piper_hardware", tmp_path, tokens)
    assert len(rows) == len(tokens)
    targets = [q for _, q in doubles["piper"].joint_targets]
    distance, pair = _nearest_approach(scenario, scenario.arms[0], targets)
    assert distance > 0, (f"seed {seed}: a target put {pair} {-1000 * distance:.1f} mm inside "
                          f"each other; units {tokens}")


# -- one box: the robot's envelope, which a scenario may only narrow ------------------------

SIDES = [(side, axis) for side in ("min", "max") for axis in range(3)]


def _with_box(name: str, arm_index: int, side: str, axis: int, delta: float) -> str:
    """The packaged scenario's text with one arm's workspace side moved by
    `delta` (m, outward positive)."""
    text = packaged_text(name)
    offset = text.index("arms:")
    # One `min: [...]` and one `max: [...]` per arm: its workspace box.
    match = list(re.finditer(rf"(?m)^(\s+{side}: )\[([^\]]+)\]", text[offset:]))[arm_index]
    values = [float(v) for v in match.group(2).split(",")]
    values[axis] += -delta if side == "min" else delta
    start, end = offset + match.start(2), offset + match.end(2)
    return text[:start] + ", ".join(f"{v:.4f}" for v in values) + text[end:]


@pytest.mark.parametrize("name,arm_index", [("piper_hardware", 0), ("agilex_dual_hardware", 0),
                                            ("agilex_dual_hardware", 1), ("franka_hardware", 0),
                                            ("piper_sim", 0)])
@pytest.mark.parametrize("side,axis", SIDES)
def test_a_box_wider_than_the_envelope_on_any_side_is_refused(name, arm_index, side, axis):
    # 5 mm past the envelope's side, wherever the packaged box has it (the sim
    # boxes are the envelope; some hardware ones lie inside it).
    scenario = load_scenario(DIAGRAMS_DIR / f"{name}.yaml")
    arm = scenario.arms[arm_index]
    model = next(d.add_model for d in scenario.directives
                 if d.add_model and d.add_model.name == arm.model_instance)
    weld = next(d.add_weld for d in scenario.directives
                if d.add_weld and d.add_weld.child.startswith(arm.model_instance + "::"))
    envelope = load_typed(SafetyEnvelope, envelope_path(model.file), root="envelope").workspace
    base = weld.X_PC.GetDeterministicValue().translation() if weld.X_PC else np.zeros(3)
    value = getattr(arm.embodiment.workspace, side)[axis]
    bound = getattr(envelope, side)[axis] + base[axis]
    text = _with_box(name, arm_index, side, axis, abs(bound - value) + 0.005)
    field = f"scenario.arms[{arm_index}].embodiment.workspace.{side}[{axis}]"
    with pytest.raises(ConfigError, match=re.escape(field) + ".*safety envelope.*never widen"):
        load_scenario_text(text)


@pytest.mark.parametrize("name,arm_index", [("piper_hardware", 0), ("agilex_dual_hardware", 1),
                                            ("franka_hardware", 0)])
@pytest.mark.parametrize("side,axis", SIDES)
def test_a_narrower_box_loads(name, arm_index, side, axis):
    text = _with_box(name, arm_index, side, axis, -0.02)
    box = load_scenario_text(text).arms[arm_index].embodiment.workspace
    assert getattr(box, side)[axis] != getattr(
        load_scenario(DIAGRAMS_DIR / f"{name}.yaml").arms[arm_index].embodiment.workspace, side)[axis]


@pytest.mark.parametrize("hardware,sim", [("piper_hardware", "piper_sim"),
                                          ("agilex_dual_hardware", "agilex_dual_sim"),
                                          ("franka_hardware", "franka_sim")])
def test_each_packaged_hardware_box_lies_inside_its_simulations(hardware, sim):
    real, simulated = load_scenario(hardware), load_scenario(sim)
    for arm in real.arms:
        box, sim_box = arm.embodiment.workspace, simulated.arm(arm.name).embodiment.workspace
        assert np.all(np.array(box.min) >= np.array(sim_box.min)), arm.name
        assert np.all(np.array(box.max) <= np.array(sim_box.max)), arm.name


def test_the_envelope_moves_with_the_base_weld():
    """The envelope is the robot's, in its base frame: a box shifted with the
    base loads; the same box with the base left behind is refused."""
    text = (DIAGRAMS_DIR / "piper_hardware.yaml").read_text()
    shifted = (text.replace("translation: [0.30, 0.0, 0.14]", "translation: [0.40, 0.0, 0.14]", 1)
               .replace("min: [0.40, -0.32, 0.0]", "min: [0.50, -0.32, 0.0]")
               .replace("max: [0.76, 0.32, 0.24]", "max: [0.86, 0.32, 0.24]"))
    assert load_scenario_text(shifted).arms[0].embodiment.workspace.max[0] == pytest.approx(0.86)
    stayed = text.replace("translation: [0.30, 0.0, 0.14]", "translation: [0.40, 0.0, 0.14]", 1)
    with pytest.raises(ConfigError, match=r"workspace\.min\[0\]: 0\.4 m .*x >= 0\.500 m"):
        load_scenario_text(stayed)


def test_a_base_turned_off_the_world_axes_turns_the_envelope_with_it():
    """Yawed 30 deg, the envelope is no world box: the packaged box (its
    near corners now beside the base) is refused, a box well inside the
    turned envelope loads."""
    text = (DIAGRAMS_DIR / "piper_hardware.yaml").read_text().replace(
        "translation: [0.30, 0.0, 0.14]",
        "translation: [0.30, 0.0, 0.14]\n      rotation: !Rpy { deg: [0, 0, 30] }", 1)
    with pytest.raises(ConfigError, match=r"scenario\.arms\[0\]\.embodiment\.workspace: its "
                                          r"corner .* past the arm's safety envelope"):
        load_scenario_text(text)
    # Ahead of the turned base: 0.25 m out along its x is (0.517, 0.125) in the world.
    inside = (text.replace("min: [0.40, -0.32, 0.0]", "min: [0.47, 0.08, 0.0]")
              .replace("max: [0.76, 0.32, 0.24]", "max: [0.56, 0.17, 0.24]"))
    assert load_scenario_text(inside).arms[0].embodiment.workspace.min == [0.47, 0.08, 0.0]


def test_a_hardware_arm_whose_model_has_no_envelope_is_refused(tmp_path):
    model = tmp_path / "my_piper.sdf"
    model.write_text("<sdf version='1.9'/>")   # never parsed: loading refuses first
    text = (DIAGRAMS_DIR / "piper_hardware.yaml").read_text().replace(
        "package://showharness_models/agilex/piper.sdf", str(model))
    with pytest.raises(ConfigError, match=r"scenario\.arms\[0\]\.model_instance: .*no safety "
                                          r"envelope \(my_piper\.envelope\.yaml"):
        load_scenario_text(text)


def test_run_refuses_a_wider_hardware_box_with_one_error_line(tmp_path, capsys):
    path = tmp_path / "wide.yaml"
    path.write_text(_with_box("piper_hardware", 0, "min", 0, 0.08))   # the old x >= 0.32
    assert cli.main(["run", "--scenario", str(path), "--tokens", "MV_UP", "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        "error: scenario.arms[0].embodiment.workspace.min[0]: 0.32 m takes the tool past")


@pytest.mark.slow
@pytest.mark.parametrize("margin", [2.0, 5.0])
def test_the_reach_check_admits_no_wrist_roll_the_driver_refuses(tmp_path, margin):
    """The interpreter's check plans with the driver's joint-limit margin: 15
    deg wrist-roll units from -11.5 deg toward the -120 deg limit. The seventh
    needs piper_joint6 at -116.3 deg: inside a 2 deg margin it runs, inside a
    5 deg one it is blocked with the reason (with the check's own 2 deg it was
    admitted there, the driver refused it and the arm stood still)."""
    path, scenario, doubles = _on_doubles("piper_hardware", tmp_path)
    for double in doubles.values():
        double.close()
    text = path.read_text().replace("joint_limit_margin_deg: 2.0",
                                    f"joint_limit_margin_deg: {margin}")
    home = "[0.0, 1.2158, -0.4017, 0.0, 0.8439, -0.2]"
    path.write_text(text.replace("  preset: piper\n", f"  preset: piper\n  home: {home}\n", 1))
    scenario = load_scenario(path)
    double = PiperCanDouble(scenario.arms[0].driver.channel, scenario.arms[0].home).start()
    out = tmp_path / "episode"
    try:
        code = cli.main(["run", "--scenario", str(path), "--policy", "scripted", "--tokens",
                         *["ROTATE_CCW"] * 7, "DONE", "--yes", "--out", str(out)])
    finally:
        double.close()
    assert code == 0
    rows = read_episode(out).steps
    assert [r["status"] for r in rows[:6]] == ["ok"] * 6
    seventh = rows[6]
    assert not any("driver_refused" in r["info"] for r in rows)
    if margin == 2.0:
        assert seventh["status"] == "ok"
    else:
        assert seventh["status"] == "blocked", seventh["reason"]
        assert "piper_joint6 would need -116" in seventh["reason"]
        assert "less a 5 deg margin" in seventh["reason"]
