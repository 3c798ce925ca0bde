"""The ft policy drives the Drake simulation closed loop, and the `train`
subcommand: runs, clear errors, merging."""

import json
import sys
from pathlib import Path

import pytest
from ft_helpers import TASK, record_demos, tiny_checkpoint, tiny_config

import torch  # noqa: E402

from showharness_drake.cli import main
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.episode import run_episode
from showharness_drake.policy_registry import FtOptions, make_policy
from showharness_drake.eval.columns import parse_policy
from showharness_drake.eval.errors import EvalError
from showharness_drake.tasks import get_task
from showharness_drake.train.loop import train
from showharness_drake.tasks.trial import prepare_trial

sys.path.append(str(Path(__file__).resolve().parents[1] / "bench"))   # ft_dagger


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    root = tmp_path_factory.mktemp("ft")
    demos = record_demos(load_scenario(DEFAULT_SCENARIO), root / "demos", [0, 1])
    checkpoint = tiny_checkpoint(root / "tiny")
    # Enough steps at a high rate, the random output head trained too, to learn
    # the units' prior: the episode then moves rather than ending on a DONE.
    train(tiny_config(checkpoint, [demos], root / "run", max_steps=30, learning_rate=5e-3,
                      modules_to_save=["lm_head"]))
    return {"demos": demos, "checkpoint": checkpoint, "run": root / "run"}


def test_an_ft_policy_episode_runs_closed_loop_and_leaves_a_full_folder(scenario, trained, tmp_path):
    import dataclasses
    task = dataclasses.replace(get_task(TASK), max_steps=8)     # a short episode is enough here
    policy = make_policy("ft", prepare_trial(scenario, task), FtOptions(str(trained["run"])))
    out = tmp_path / "episode"
    result = run_episode(prepare_trial(scenario, task, seed=5), policy, out)
    assert result.steps >= 2, "the trained tiny model ended the episode on its first unit"
    metadata = read_metadata(out)
    assert metadata["status"] == "finished" and metadata["policy"] == "ft"
    rows = read_episode(out).steps
    calls = [json.loads(line) for line in (out / "calls.jsonl").read_text().splitlines()]
    assert len(rows) == result.steps and len(calls) == result.steps
    actions = json.loads((trained["run"] / "ft_config.json").read_text())["actions"]
    for row, call in zip(rows, calls):
        assert set(call["candidates"]) == set(actions)
        assert abs(sum(call["candidates"].values()) - 1) < 1e-6
        assert call["chosen"] == max(call["candidates"], key=call["candidates"].get) == row["token"]
        assert call["frame_pixel_sha256"] == row["frame_pixel_sha256"]   # the frames it was shown
        for view in ("agentview", "wrist"):
            assert (out / row["frames"][view]).is_file()
    assert calls[1]["recent_moves"] == [rows[0]["token"]]
    move_step = json.loads((trained["run"] / "ft_config.json").read_text())["move_step"]
    assert move_step and all(r["step_size"] == move_step for r in rows if r["kind"] == "move")
    assert (out / "frames" / "wrist" / "final.png").is_file()

    # Greedy decoding within the units' trie: also valid units, logged per token.
    short = dataclasses.replace(task, max_steps=2)
    trie = make_policy("ft", prepare_trial(scenario, short),
                       FtOptions(str(trained["run"]), decoding="trie"))
    run_episode(prepare_trial(scenario, short, seed=5), trie, tmp_path / "trie")
    calls = [json.loads(line) for line in (tmp_path / "trie" / "calls.jsonl").read_text().splitlines()]
    assert calls and all(c["decoding"] == "trie" and c["chosen"] in actions for c in calls)


def test_sampling_draws_each_unit_by_its_scored_probability_reproducibly(trained):
    from collections import Counter
    from showharness_drake.agent.policy import Observation
    from showharness_drake.data.episodes import read_rgb
    from showharness_drake.train.policy import FtPolicy
    frames = trained["demos"] / "seed0" / "frames"
    observation = Observation(step=0, time=0.0, task=get_task(TASK).instruction,
                              images={v: read_rgb(frames / v / "0000.png") for v in ("agentview", "wrist")},
                              proprio=None, history=())
    policy = FtPolicy(trained["run"], device="cpu", decoding="sample")

    def draws(seed, count):
        calls = []
        policy.attach_logs(calls.append, lambda record: None)
        policy.reset("", seed)
        chosen = [policy.decide(observation).actions[0].token for _ in range(count)]
        assert [c["chosen"] for c in calls] == chosen
        return chosen, calls[0]["candidates"]

    chosen, probs = draws(3, 150)
    assert set(chosen) <= set(probs) and max(probs.values()) < 0.9   # a choice to draw from
    counts = Counter(chosen)
    for unit, p in probs.items():    # within 4.5 standard deviations of its probability
        assert abs(counts[unit] / 150 - p) <= 4.5 * (p * (1 - p) / 150) ** 0.5 + 1e-9, (unit, p, counts)
    assert draws(3, 40)[0] == chosen[:40]        # the episode's seed gives the same draws
    assert draws(4, 40)[0] != chosen[:40]


def test_relabelling_lets_the_ft_policy_drive_and_labels_each_state_with_the_oracle(
        scenario, trained, tmp_path):
    import dataclasses
    from ft_dagger import RelabellingPolicy
    from showharness_drake.train.policy import FtPolicy
    from showharness_drake.train.samples import load_dataset
    task = dataclasses.replace(get_task(TASK), max_steps=6)
    labels = tmp_path / "dagger" / "labels.jsonl"
    trial = prepare_trial(scenario, task)
    policy = RelabellingPolicy(FtPolicy(trained["run"], device="cpu"),
                               make_policy("oracle", trial), labels, "seed000")
    out = tmp_path / "episode"
    result = run_episode(trial, policy, out)
    rows = read_episode(out).steps
    calls = [json.loads(line) for line in (out / "calls.jsonl").read_text().splitlines()]
    dataset = load_dataset([labels])
    assert len(dataset.samples) == policy.relabelled == result.steps == len(rows)
    # From the same start the oracle's first label is its demonstration's first unit.
    demo = read_episode(trained["demos"] / "seed0").steps
    assert dataset.samples[0].answer == demo[0]["token"]
    for sample, row, call in zip(dataset.samples, rows, calls):
        # The learner's translations are executed; every other unit is the oracle's.
        both_moves = call["chosen"].startswith("MV_") and sample.answer.startswith("MV_")
        assert row["token"] == (call["chosen"] if both_moves else sample.answer)
        assert all(p.is_file() for p in sample.images) and len(sample.images) == 2
    executed = [r["token"] for r in rows]
    assert [list(s.recent) for s in dataset.samples] == [executed[:i][::-1][:5] for i in range(len(rows))]
    assert policy.agreed == sum(c["chosen"] == s.answer for c, s in zip(calls, dataset.samples))

    # DAgger's beta = 1: every unit goes the oracle's way, as in its demonstration.
    expert = RelabellingPolicy(FtPolicy(trained["run"], device="cpu"), make_policy("oracle", trial),
                               tmp_path / "all_expert" / "labels.jsonl", "seed000", expert_share=1.0)
    run_episode(trial, expert, tmp_path / "expert_episode")
    executed = read_episode(tmp_path / "expert_episode").tokens
    assert executed == [r["token"] for r in demo[:len(executed)]]
    with pytest.raises(ValueError, match="expert_share"):
        RelabellingPolicy(expert.learner, expert.expert, labels, "x", expert_share=1.5)


def test_train_subcommand_trains_and_merges_and_the_merged_model_scores_the_same(trained, tmp_path, capsys):
    out = tmp_path / "cli_run"
    config = tmp_path / "train.yaml"
    config.write_text(f"model: {trained['checkpoint']}\nlora_rank: 4\nlora_alpha: 8\nimage_size: 64\n"
                      "batch_size: 4\ngrad_accum: 1\nholdout_fraction: 0.5\n")
    code = main(["train", "--config", str(config), "--data", str(trained["demos"]), "--out", str(out),
                 "--max-steps", "2", "--lora-dropout", "0", "--max-grad-norm", "0.5"])
    assert code == 0, capsys.readouterr().err
    assert "trained 2 steps" in capsys.readouterr().out
    saved = (out / "train_config.yaml").read_text()
    assert "lora_rank: 4" in saved and "max_steps: 2" in saved      # YAML, then flags
    assert "max_grad_norm: 0.5" in saved
    assert main(["train", "--out", str(out), "--merge-only"]) == 0
    merged = out / "merged"
    assert not (merged / "adapter_config.json").exists() and (merged / "config.json").is_file()
    from showharness_drake.train.merge import merge_adapter
    merge_adapter(out, tmp_path / "merged32", dtype="float32")
    from showharness_drake.train.policy import _load
    from showharness_drake.train.samples import load_dataset
    from showharness_drake.train.scoring import score_units
    from showharness_drake.data.episodes import read_rgb
    adapter_model, processor = _load(str(out), "cpu")
    merged_model, _ = _load(str(tmp_path / "merged32"), "cpu")
    sample = load_dataset([trained["demos"]]).samples[5]
    actions = tuple(json.loads((out / "ft_config.json").read_text())["actions"])
    prompt = processor.encode_prompt(sample.messages(actions, False), [read_rgb(p) for p in sample.images])
    a = score_units(adapter_model, processor, prompt, actions)
    b = score_units(merged_model, processor, prompt, actions)
    assert all(abs(a[u] - b[u]) < 1e-3 for u in actions)


def test_train_errors_are_one_line_and_exit_2(trained, tmp_path, capsys):
    assert main(["train", "--data", str(trained["demos"]), "--model", str(tmp_path / "no_such"),
                 "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --model") and "put the checkpoint folder" in err and err.count("\n") == 1
    assert main(["train", "--data", str(tmp_path / "missing"), "--model", str(trained["checkpoint"]),
                 "--out", str(tmp_path / "x")]) == 2
    assert "error: --data" in capsys.readouterr().err
    assert main(["train", "--image-size", "100", "--data", str(trained["demos"])]) == 2
    assert "train.image_size: must be a multiple of 32" in capsys.readouterr().err
    assert main(["train", "--max-grad-norm", "-1", "--data", str(trained["demos"])]) == 2
    assert "error: train.max_grad_norm: must be in [0, 1000] (0: no clipping)" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("lora_rank: big\n")
    assert main(["train", "--config", str(bad), "--data", str(trained["demos"])]) == 2
    assert "error: train.lora_rank:" in capsys.readouterr().err
    assert main(["train", "--data", str(trained["demos"]), "--model", str(trained["checkpoint"]),
                 "--out", str(trained["run"])]) == 2
    assert "already holds a run; pass --resume" in capsys.readouterr().err


def test_sim_and_eval_name_the_ft_run(trained, tmp_path, capsys):
    assert main(["sim", "--policy", "ft", "--out", str(tmp_path / "e")]) == 2
    assert "needs --model-path" in capsys.readouterr().err
    assert main(["sim", "--policy", "ft", "--model-path", str(tmp_path)]) == 2
    assert "no ft_config.json there" in capsys.readouterr().err
    spec = parse_policy(f"ft:{trained['run']}")
    assert spec.kind == "ft" and spec.options == FtOptions(str(trained["run"]))
    with pytest.raises(EvalError, match="name the run folder"):
        parse_policy("ft:")
