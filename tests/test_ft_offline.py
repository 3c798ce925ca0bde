"""The fine-tuned loop offline (docs/finetune.md, "Try it offline"): a tiny
random checkpoint of the real architecture from the command line, trained on
the episodes `dataset collect` writes where the docs say, then driving `sim`."""

import json

import pytest

from showharness_drake.cli import main

pytest.importorskip("peft")


def test_init_tiny_refuses_a_folder_that_holds_something(tmp_path, capsys):
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "notes.txt").write_text("mine")
    assert main(["train", "--init-tiny", str(tmp_path / "taken")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: --init-tiny {tmp_path / 'taken'}: the folder is not empty; name a new one")
    assert [p.name for p in (tmp_path / "taken").iterdir()] == ["notes.txt"]


@pytest.mark.slow
def test_the_documented_offline_loop_runs_end_to_end(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)           # the docs' relative paths, as a newcomer types them
    assert main(["dataset", "collect", "--task", "block_to_plate", "--policy", "oracle",
                 "--episodes", "2", "--out", "data/sim_block"]) == 0
    assert main(["train", "--init-tiny", "runs/ft/tiny"]) == 0
    config = json.loads((tmp_path / "runs/ft/tiny/config.json").read_text())
    assert config["architectures"] == ["Qwen3_5ForConditionalGeneration"]
    layers = config["text_config"]["layer_types"]
    assert {"linear_attention", "full_attention"} <= set(layers)
    assert main(["train", "--data", "data/sim_block", "--model", "runs/ft/tiny",
                 "--out", "runs/ft/tiny_run", "--max-steps", "2", "--image-size", "64",
                 "--batch-size", "2", "--grad-accum", "1"]) == 0
    capsys.readouterr()
    assert main(["sim", "--policy", "ft", "--model-path", "runs/ft/tiny_run",
                 "--scenario-text", "{decision: {max_steps: 3}}", "--out", "runs/ft_sim"]) in (0, 1)
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("success=")
    assert (tmp_path / "runs/ft_sim/calls.jsonl").read_text().count("\n") >= 1
