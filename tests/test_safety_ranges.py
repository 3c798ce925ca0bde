"""Every safety field has a range (docs/reliability.md, "Inputs refused before
anything runs"): a value past its upper bound (driver limits, driver and
camera rates and timeouts, step sizes, gains, forces, the decision loop's
periods and budgets) is refused when the scenario loads, with the field's
path named; the packaged scenarios are inside every range."""

import dataclasses

import pytest
import yaml

from config_helpers import load_scenario_text
from showharness_drake.config_errors import ConfigError
from showharness_drake.paths import resolve_scenario
from showharness_drake.scenario import DecisionConfig, load_scenario
from showharness_drake.station.hardware import config as hardware
from scenario_texts import packaged_text

ARM = "arms[0]"
# (scenario, field path from the file's root, its upper bound)
FIELDS = [(s, f"{ARM}.driver.limits.{name}", float(bound["at_most"]))
          for s in ("piper_hardware", "franka_hardware")
          for name, bound in hardware.LIMIT_RANGES.items()
          if s == "piper_hardware" or name != "max_joint_speed_deg"] + [
    ("piper_hardware", f"{ARM}.driver.stream_rate", 1000.0),
    ("piper_hardware", f"{ARM}.driver.gripper_effort", 5.0),
    ("franka_hardware", f"{ARM}.driver.gripper_speed", 0.1),
    ("franka_hardware", f"{ARM}.driver.dynamics_factor", 1.0),
    ("piper_hardware", "camera_drivers.agentview.fps", 90),          # RealSense
    ("piper_hardware", "camera_drivers.agentview.timeout", 5.0),
    ("piper_hardware", "camera_drivers.wrist.timeout", 5.0),           # OpenCV
    ("franka_hardware_franky_sim", "camera_drivers.wrist.fps", 240.0),  # image folder
    ("franka_hardware_franky_sim", "camera_drivers.wrist.timeout", 5.0),
    *[("franka_sim", f"{ARM}.embodiment.{name}", 0.2)
      for name in ("fine_step", "coarse_step", "max_translation_per_step")],
    *[("franka_sim", f"{ARM}.embodiment.{name}", 180.0)
      for name in ("rotation_step_deg", "max_rotation_per_step_deg", "max_tilt_deg")],
    ("franka_sim", f"{ARM}.controller.translational_frequency", 100.0),
    ("franka_sim", f"{ARM}.controller.rotational_frequency", 100.0),
    ("franka_sim", f"{ARM}.controller.damping_ratio", 10.0),
    ("piper_sim", f"{ARM}.controller.move_time", 10.0),
    ("franka_sim", f"{ARM}.gripper.force_limit", 70.0),
    ("franka_sim", "decision.check_period", 0.5),
    ("franka_sim", "decision.position_tolerance", 0.02),
    ("franka_sim", "decision.rotation_tolerance_deg", 15.0),
    ("franka_sim", "decision.speed_tolerance", 0.1),
    ("franka_sim", "decision.gripper_speed_tolerance", 0.1),
    ("franka_sim", "decision.move_time_budget", 60.0),
    ("franka_sim", "decision.gripper_time_budget", 60.0),
    ("franka_sim", "decision.done_settle_time", 30.0),
    ("franka_sim", "decision.gripper_min_time", 1.5),     # at most the gripper's budget
]
# Numeric fields that bound no motion, time or force (names, counts, flags).
NOT_SAFETY = {"device", "max_steps"}


def _steps(path: str) -> list:
    """'arms[0].driver.limits.x' -> ['arms', 0, 'driver', 'limits', 'x']."""
    steps = []
    for part in path.split("."):
        name, _, index = part.partition("[")
        steps.append(name)
        if index:
            steps.append(int(index.rstrip("]")))
    return steps


def with_value(text: str, path: str, value: str) -> str:
    """`text` with the YAML value at `path` replaced by `value` (the key is
    added to its mapping when the file leaves it at its default)."""
    node = yaml.compose(text, Loader=yaml.SafeLoader)
    steps = _steps(path)
    for step in steps[:-1]:
        if isinstance(step, int):
            node = node.value[step]
        else:
            node = next(v for k, v in node.value if k.value == step)
    last = steps[-1]
    if isinstance(last, int):
        target = node.value[last]
        return text[:target.start_mark.index] + value + text[target.end_mark.index:]
    for key, target in node.value:
        if key.value == last:
            return text[:target.start_mark.index] + value + text[target.end_mark.index:]
    first = node.value[0][0].start_mark
    added = f"{last}: {value}, " if node.flow_style else f"{last}: {value}\n" + " " * first.column
    return text[:first.index] + added + text[first.index:]


def refusal(text: str) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        load_scenario_text(text)
    return e.value


def _lookup(value, steps: list):
    for step in steps:
        value = value[step] if isinstance(step, int) or isinstance(value, dict) else getattr(value, step)
    return value


@pytest.mark.parametrize("value", ["over", "huge"])
@pytest.mark.parametrize("scenario,path,bound", FIELDS, ids=str)
def test_a_safety_field_past_its_upper_bound_is_refused_and_named(scenario, path, bound, value):
    text = packaged_text(scenario)
    integer = isinstance(_lookup(load_scenario(scenario), _steps(path)), int)
    load_scenario_text(with_value(text, path, repr(bound)))            # the bound itself holds
    if integer:
        too_large = str(bound + 1 if value == "over" else 10**9)
    else:
        too_large = repr(bound * 1.01 + 1e-6) if value == "over" else "1.0e+9"
    error = refusal(with_value(text, path, too_large))
    assert error.field == f"scenario.{path}", error
    assert "at most" in str(error) or "less than" in str(error), error


def test_every_numeric_safety_field_is_in_the_table():
    """A new numeric field of a driver, camera, gripper or decision config
    needs a range here (and in its validate())."""
    covered = {path.rsplit(".", 1)[-1] for _, path, _ in FIELDS}
    for cls in (hardware.DriverLimits, hardware.FrankyDriver, hardware.PiperCanDriver,
                hardware.RealSenseCamera, hardware.OpenCvCamera, hardware.ImageFolderCamera,
                DecisionConfig):
        for field in dataclasses.fields(cls):
            if field.type in (int, float) and field.name not in NOT_SAFETY:
                assert field.name in covered, f"{cls.__name__}.{field.name}"


@pytest.mark.parametrize("value,refused", [(2.0, False), (2.03, True), (1.0e+9, True)])
def test_a_workspace_corner_past_its_bound_is_refused(value, refused):
    """On the embodiment alone: in a scenario the arm's safety envelope
    (safety_envelope.py) is the tighter bound and speaks first."""
    embodiment = load_scenario("franka_sim").arms[0].embodiment
    embodiment.workspace.max[1] = value
    if refused:
        with pytest.raises(ConfigError) as e:
            embodiment.validate()
        assert e.value.field == "embodiment.workspace.max[1]" and "at most" in str(e.value)
    else:
        embodiment.validate()


@pytest.mark.parametrize("time_step,refused", [(0.1, False), (0.11, True), (1.0e+9, True)])
def test_a_diff_ik_time_step_past_its_bound_is_refused(time_step, refused):
    """The one controller no packaged scenario uses: its block is swapped in."""
    text = with_value(packaged_text("franka_sim"), f"{ARM}.controller",
                      f"!DiffIkJointPd {{time_step: {time_step!r}, joint_kp: [600, 600, 600, 600, "
                      "250, 150, 50], joint_kd: [50, 50, 50, 50, 15, 12, 5]}\n  ")
    if refused:
        assert refusal(text).field == f"scenario.{ARM}.controller.time_step"
    else:
        load_scenario_text(text)


def test_a_slow_joint_stream_is_refused():
    """The speed caps hold per stream period: a slow stream moves in jumps."""
    text = with_value(resolve_scenario("piper_hardware").read_text(),
                      f"{ARM}.driver.stream_rate", "49.0")
    assert refusal(text).field == f"scenario.{ARM}.driver.stream_rate"


@pytest.mark.parametrize("name", ["franka_sim", "piper_sim", "agilex_dual_sim", "franka_hardware",
                                  "franka_hardware_franky_sim", "piper_hardware",
                                  "agilex_dual_hardware"])
def test_the_packaged_scenarios_are_inside_every_range(name):
    load_scenario(name)
