
import pytest

from config_helpers import load_embodiment, load_scenario_text
from showharness_drake.config_errors import ConfigError
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.scenario import load_scenario
from scenario_texts import inline_presets


def test_default_scenario_loads(scenario):
    assert scenario.plant_config.time_step > 0
    assert [c.name for c in scenario.cameras] == ["agentview", "wrist"]
    assert scenario.cameras[0].width == 256
    assert scenario.embodiment.fine_step == 0.02 and scenario.embodiment.coarse_step == 0.04
    (arm,) = scenario.arms
    assert arm.name == "franka" and len(arm.arm_joints) == 7 and len(arm.home) == 7
    assert type(arm.controller).__name__ == "CartesianImpedance"
    assert arm.embodiment.hand.fingertip_below_tcp == 0.02 and arm.gripper.force_limit == 30.0


def _with(old, new):
    text = inline_presets(DEFAULT_SCENARIO.read_text())
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize("old,new,field", [
    ("    fine_step: 0.02", "    fine_step: big", "scenario.arms[0].embodiment.fine_step"),
    ("    fine_step: 0.02", "    fine_stp: 0.02", "scenario.arms[0].embodiment"),
    ("  controller: !CartesianImpedance", "  controller: !Pid", "scenario.arms[0].controller"),
    ("    damping_ratio: 1.0", "    damping_rato: 1.0", "scenario.arms[0].controller"),
    ("  home: [0.0, -0.55, 0.0, -2.25, 0.0, 1.7, 0.785]", "  home: [0.0]", "scenario.arms[0].home"),
    ("  tcp_frame: panda_tcp", "  tcp_frame: ''", "scenario.arms[0].tcp_frame"),
    ("    force_limit: 30.0", "    force_limit: -1.0", "scenario.arms[0].gripper.force_limit"),
    ("  - [0.0, 0.0, 1.0]", "  - [0.0, 0.0, 2.0]", "scenario.arms[0].embodiment.semantic_to_motion"),
    ("  - [1.0, 0.0, 0.0]", "  - [0.0, 1.0, 0.0]", "scenario.arms[0].embodiment.semantic_to_motion"),
    ("reference_view: agentview", "reference_view: top", "scenario.reference_view"),
    ("  time_step:", "  time_stp:", "scenario.plant_config"),
    ("  width: 256", "  width: wide", "scenario.cameras"),
    ("  friction: 0.7", "  friction: -0.7", "scenario.support_surface.friction"),
    ("  height: 0.0", "  height: .nan", "scenario.support_surface.height"),
    ("  friction: 0.7", "  fricton: 0.7", "scenario.support_surface"),
    ("renderer: auto", "renderer: opengl", "scenario.renderer"),
])
def test_broken_scenarios_name_the_field(old, new, field):
    with pytest.raises(ConfigError) as e:
        load_scenario_text(_with(old, new))
    assert str(e.value).startswith(field), str(e.value)


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_scenario(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("embodiment: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_scenario(bad)


def test_embodiment_loads_alone(tmp_path):
    path = tmp_path / "e.yaml"
    path.write_text("fine_step: 0.01\ncoarse_step: 0.02\n")
    spec = load_embodiment(path)
    assert spec.step_for("fine") == 0.01 and spec.step_for("coarse") == 0.02
    path.write_text("fine_step: -1\n")
    with pytest.raises(ConfigError, match="fine_step"):
        load_embodiment(path)


def test_support_surface_defaults_to_the_table_top_and_can_be_switched_off():
    text = DEFAULT_SCENARIO.read_text()
    start, end = text.index("support_surface:"), text.index("plant_config:")
    assert load_scenario_text(text[:start] + text[end:]).support_surface.height == 0.0
    off = load_scenario_text(text[:start] + "support_surface: null\n\n" + text[end:])
    assert off.support_surface is None


def test_a_bare_name_finds_the_packaged_scenario_and_a_path_wins(tmp_path, monkeypatch):
    from showharness_drake.paths import resolve_scenario
    monkeypatch.chdir(tmp_path)
    assert resolve_scenario("franka_sim") == resolve_scenario("franka_sim.yaml") == DEFAULT_SCENARIO
    assert load_scenario("franka_sim").cameras[0].name == "agentview"
    (tmp_path / "franka_sim.yaml").write_text(_with("  fine_step: 0.02", "  fine_step: 0.015"))
    assert load_scenario("franka_sim.yaml").embodiment.fine_step == 0.015   # the file here
    assert load_scenario("franka_sim").embodiment.fine_step == 0.02     # the packaged one
    with pytest.raises(ConfigError, match=r"^scenario: file not found: franka_real .*packaged "
                                          r"scenario: .*franka_sim"):
        load_scenario("franka_real")
    with pytest.raises(ConfigError, match="file not found"):
        load_scenario("sub/franka_sim.yaml")        # a path is never looked up in the package
