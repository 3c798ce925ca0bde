"""Scenario layering (showharness_drake/scenario_layers.py, docs/architecture.md
"Scenarios"): each robot's arm block is written once, in its preset, and a
scenario's arms lay their own fields over it; --scenario-text is laid over the
loaded scenario on every command that takes --scenario, with the same checks
and field-named errors as the file."""

import json

import cv2
import pytest

from showharness_drake import cli
from showharness_drake.config_errors import ConfigError
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.eval.results import read_results
from showharness_drake.paths import DIAGRAMS_DIR, packaged_scenarios
from config_helpers import load_scenario_text
from showharness_drake.scenario import CartesianImpedance, IkJointTargets, load_scenario
from showharness_drake.yaml_limits import MAX_NODES

PIPER_ARM = "- name: piper\n  model_instance: piper\n  preset: piper\n"


def _piper_sim(arm: str = PIPER_ARM) -> str:
    text = (DIAGRAMS_DIR / "piper_sim.yaml").read_text()
    start, end = text.index("\narms:\n") + 1, text.index("\ncameras:\n") + 1
    return text[:start] + "arms:\n" + arm + "\n" + text[end:]


def test_each_robots_arm_block_is_written_once():
    """No packaged scenario spells out an arm's joints: each names its robot's
    preset, and every arm of the same robot gets the same joints and hand."""
    for name in packaged_scenarios():
        text = (DIAGRAMS_DIR / f"{name}.yaml").read_text()
        assert "arm_joints:" not in text and "finger_joints:" not in text, name
        assert "fingertip_below_tcp" not in text and "semantic_to_motion" not in text, name
    arms = [a for name in packaged_scenarios() for a in load_scenario(name).arms]
    for robot in ("piper", "franka"):
        same = {(tuple(a.arm_joints), a.tcp_frame, a.embodiment.hand.fingertip_below_tcp)
                for a in arms if a.embodiment.name == robot}
        assert len(same) == 1, (robot, same)
    assert len([a for a in arms if a.embodiment.name == "piper"]) == 6


def test_an_arm_lays_its_fields_over_its_preset():
    box = "  embodiment:\n    workspace: {min: [0.45, -0.2, 0.0], max: [0.7, 0.2, 0.2]}\n"
    arm = load_scenario_text(_piper_sim(PIPER_ARM + box)).arms[0]
    assert arm.embodiment.workspace.min == [0.45, -0.2, 0.0]
    assert arm.embodiment.fine_step == 0.02 and arm.embodiment.hand.fingertip_below_tcp == 0.015
    assert isinstance(arm.controller, IkJointTargets) and arm.controller.joint_kp[0] == 300.0
    # An untagged mapping merges into the preset's controller; a tagged one replaces it.
    merged = load_scenario_text(_piper_sim(PIPER_ARM + "  controller: {move_time: 0.3}\n")).arms[0]
    assert merged.controller.move_time == 0.3 and merged.controller.joint_kd[0] == 12.0
    swapped = load_scenario_text(_piper_sim(PIPER_ARM + "  controller: !CartesianImpedance {}\n"))
    assert swapped.arms[0].controller == CartesianImpedance()


def test_a_preset_value_is_checked_and_named_where_it_lands(tmp_path):
    preset = tmp_path / "my_piper.yaml"
    preset.write_text(_packaged_preset("piper").replace("fine_step: 0.02", "fine_step: 0.5"))
    scenario = tmp_path / "s.yaml"
    scenario.write_text(_piper_sim(PIPER_ARM.replace("preset: piper", "preset: my_piper.yaml")))
    with pytest.raises(ConfigError) as e:
        load_scenario(scenario)       # the preset's path is relative to the scenario file
    assert str(e.value).startswith("scenario.arms[0].embodiment.fine_step: must be at most 0.2")
    with pytest.raises(ConfigError, match=r"^scenario\.arms\[0\]\.preset: no robot preset 'nope'"):
        load_scenario_text(_piper_sim(PIPER_ARM.replace("preset: piper", "preset: nope")))


def _packaged_preset(name: str) -> str:
    from showharness_drake.scenario_layers import preset_path
    return preset_path(name, None, "preset").read_text()


def test_presets_count_toward_the_size_limit():
    """A few bytes per arm naming a preset of ~100 values: bounded as aliases are."""
    arms = "".join(f"- {{name: a{i}, model_instance: piper, preset: piper}}\n" for i in range(200))
    with pytest.raises(ConfigError, match=rf"the presets of this scenario's arms add more than "
                                          rf"{MAX_NODES}"):
        load_scenario_text(_piper_sim(arms))


def test_the_override_changes_fields_and_merges_named_items():
    base = load_scenario("agilex_dual_sim")
    over = load_scenario("agilex_dual_sim", "{decision: {max_steps: 7}, cameras: [{name: wrist_x, "
                                            "width: 64, height: 64, focal: !FovDegrees {y: 60.0}}, "
                                            "{name: agentview, width: 128}], "
                                            "arms: [{name: right, embodiment: {fine_step: 0.01}}]}")
    assert over.decision.max_steps == 7 and over.decision.check_period == base.decision.check_period
    assert [c.name for c in over.cameras] == [c.name for c in base.cameras] + ["wrist_x"]
    assert over.camera("agentview").width == 128 and over.camera("agentview").height == 256
    assert repr(over.camera("agentview").X_PB) == repr(base.camera("agentview").X_PB)
    assert over.arm("right").embodiment.fine_step == 0.01
    assert over.arm("left") == base.arm("left")
    assert over.arm("right").embodiment.workspace == base.arm("right").embodiment.workspace
    assert repr(load_scenario("agilex_dual_sim", "{}")) == repr(base)


def test_sim_runs_with_the_override(tmp_path):
    out = tmp_path / "ep"
    text = ("{decision: {max_steps: 1}, cameras: [{name: agentview, width: 128, height: 96}], "
            "arms: [{name: franka, embodiment: {fine_step: 0.01}}]}")
    assert cli.main(["sim", "--policy", "scripted", "--tokens", "MV_UP", "MV_UP", "--out", str(out),
                     "--scenario-text", text]) == 1
    (row,) = read_episode(out).steps
    assert row["result"]["applied_translation"] == pytest.approx([0.0, 0.0, 0.01])
    assert read_metadata(out)["result"]["reason"] == "step_cap"
    assert cv2.imread(str(out / "frames" / "agentview" / "0000.png")).shape[:2] == (96, 128)


BAD = [("{decision: {max_stepz: 3}}", "scenario.decision: unknown field(s) ['max_stepz']"),
       ("{decision: {max_steps: 0}}", "scenario.decision.max_steps: must be positive"),
       ("{arms: [{name: ARM, embodiment: {fine_step: big}}]}",
        "scenario.arms[0].embodiment.fine_step: could not convert"),
       ("{arms: [{name: ARM, controller: {move_time: .nan}}]}", "scenario.arms[0].controller"),
       ("{cameras: [{name: agentview, width: 0}]}", "scenario.cameras[0].width: must be 1..4096"),
       ("{decision: {max_steps: 3, max_steps: 4}}", "scenario.decision.max_steps: duplicate key"),
       ("[1, 2]", "--scenario-text: expected a mapping at the top level"),
       ("a: &a [x, x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
        "c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: [*c, *c, *c, *c, *c, *c, *c, *c, *c, *c]\n",
        "--scenario-text: the YAML text has more than 10000 values")]
COMMANDS = [["sim", "--policy", "scripted", "--tokens", "MV_UP", "--scenario", "piper_sim"],
            ["analyze", "--scenario", "piper_sim", "--checks", "reach"],
            ["run", "--scenario", "piper_hardware", "--tokens", "MV_UP", "--dry-run"],
            ["gumi", "--scenario", "piper_sim", "--port", "0"],
            ["eval", "--suite", "smoke", "--scenario", "piper_sim", "--trials", "1"],
            ["dataset", "collect", "--scenario", "piper_sim", "--episodes", "1"]]


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c[:2]))
@pytest.mark.parametrize("text,error", BAD, ids=lambda v: v[:24] if isinstance(v, str) else v)
def test_a_bad_override_is_one_error_line_naming_the_field(command, text, error, tmp_path, capsys,
                                                           monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    rc = cli.main(command + ["--out", str(out), "--scenario-text", text.replace("ARM", "piper")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith(f"error: {error}"), err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_envelope_refuses_a_wider_hardware_box_given_as_an_override(capsys):
    wider = "{arms: [{name: piper, embodiment: {workspace: {min: [0.32, -0.32, 0.0]}}}]}"
    assert cli.main(["run", "--scenario", "piper_hardware", "--tokens", "MV_UP", "--dry-run",
                     "--scenario-text", wider]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        "error: scenario.arms[0].embodiment.workspace.min[0]: 0.32 m takes the tool past the "
        "arm's safety envelope"), err
    rig = "{arms: [{name: right, embodiment: {workspace: {max: [0.76, 0.06, 0.30]}}}]}"
    with pytest.raises(ConfigError, match=r"^scenario\.arms\[1\]\.embodiment\.workspace\.max\[2\]"):
        load_scenario("agilex_dual_hardware", rig)


@pytest.mark.parametrize("workers", [1, 2])
def test_eval_and_collect_run_their_trials_with_the_override(tmp_path, workers):
    """In this process and in worker processes alike; run.json keeps the text,
    and a resume with another text is refused, as one of another scenario is."""
    out = tmp_path / "eval"
    args = ["eval", "--suite", "smoke", "--policy", "scripted:MV_UP,MV_UP,MV_UP", "--trials",
            str(workers), "--workers", str(workers), "--out", str(out)]
    assert cli.main(args + ["--scenario-text", "{decision: {max_steps: 1}}"]) == 0
    rows = read_results(out / "results.jsonl")
    assert rows and all(r["steps"] == 1 and r["reason"] == "step_cap" for r in rows), rows
    assert json.loads((out / "run.json").read_text())["scenario_text"] == "{decision: {max_steps: 1}}"
    assert cli.main(args + ["--scenario-text", "{decision: {max_steps: 2}}"]) == 2
    assert cli.main(args) == 2
    data = tmp_path / "data"
    assert cli.main(["dataset", "collect", "--policy", "scripted:MV_UP,MV_UP", "--episodes", "1",
                     "--keep-failed", "--out", str(data), "--scenario-text",
                     "{decision: {max_steps: 1}}"]) == 0
    (row,) = read_results(data / "results.jsonl")
    assert row["steps"] == 1 and row["reason"] == "step_cap"
