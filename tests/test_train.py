"""LoRA training of a tiny randomly initialised Qwen3.5 VLM (the real
architecture from a small config) on real oracle demonstrations."""

import json
import sys
from pathlib import Path

import pytest
from ft_helpers import record_demos, tiny_checkpoint, tiny_config

import torch  # noqa: E402  (ft_helpers pins one thread first)
from peft import PeftModel
from transformers import Qwen3_5ForConditionalGeneration

from showharness_drake.train.collate import IGNORE, collate, encode_sample
from showharness_drake.train.loop import clipped_step, train
from showharness_drake.train.model import (DT_RANGE, add_lora, load_base_model, load_processor,
                                           parameter_counts, qwen3_5_2b_config)
from showharness_drake.train.samples import DatasetError, load_dataset
from showharness_drake.train.scoring import greedy_trie, probabilities, score_units

sys.path.append(str(Path(__file__).resolve().parents[1] / "bench"))   # ft_vision_pretrain


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    return record_demos(load_scenario(DEFAULT_SCENARIO), tmp_path_factory.mktemp("demos"), [0, 1])


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return tiny_checkpoint(tmp_path_factory.mktemp("tiny"))


def test_the_loss_is_the_cross_entropy_of_the_answer_tokens_alone(demos, checkpoint):
    dataset = load_dataset([demos])
    processor = load_processor(checkpoint, 64)
    model = load_base_model(checkpoint).eval()
    samples = [dataset.samples[3], dataset.samples[-1]]       # a move and the terminal DONE
    encoded = [encode_sample(processor, s, dataset.actions) for s in samples]
    batch = collate(encoded, processor.pad_token_id)
    with torch.no_grad():
        output = model(**batch)
    log_probs = torch.log_softmax(output.logits.double(), -1)
    terms = []
    for row, (sample, e) in enumerate(zip(samples, encoded)):
        answer = processor.answer_ids(sample.answer)
        prompt_length = e["input_ids"].numel() - len(answer)
        # Every prompt position is masked; the answer's ids are the labels.
        assert (e["labels"][:prompt_length] == IGNORE).all()
        assert e["labels"][prompt_length:].tolist() == answer
        assert processor.tokenizer.decode(answer) == sample.answer + "<|im_end|>"
        for k, token in enumerate(answer):     # the logit before each answer token predicts it
            terms.append(-log_probs[row, prompt_length - 1 + k, token])
    by_hand = torch.stack(terms).mean()
    assert abs(float(output.loss) - float(by_hand)) < 1e-5
    # Padding and prompt tokens do not count: the mean has exactly the answers' terms.
    assert (batch["labels"] != IGNORE).sum() == len(terms)


def test_a_frame_that_cannot_be_decoded_any_more_is_one_error_naming_the_episode(demos, checkpoint,
                                                                               tmp_path):
    import shutil
    copy = tmp_path / "demos"
    shutil.copytree(demos, copy)
    dataset = load_dataset([copy])
    processor = load_processor(checkpoint, 64)
    sample = dataset.samples[0]
    sample.images[0].write_bytes(b"not a png any more")
    with pytest.raises(DatasetError, match=rf"{sample.episode}: cannot read the frame .*"
                                           rf"{sample.images[0].name}"):
        encode_sample(processor, sample, dataset.actions)


def test_training_changes_only_the_lora_weights(demos, checkpoint, tmp_path, capsys):
    before = {k: v.clone() for k, v in load_base_model(checkpoint).state_dict().items()}
    result = train(tiny_config(checkpoint, [demos], tmp_path / "run", max_steps=3))
    assert result.steps == 3 and 0 < result.trainable < result.total
    assert "trainable parameters:" in capsys.readouterr().out
    model = PeftModel.from_pretrained(load_base_model(checkpoint), tmp_path / "run")
    lora, base = {}, {}
    for name, value in model.state_dict().items():
        (lora if "lora_" in name else base)[name] = value
    plain = {k.replace("base_model.model.", "").replace(".base_layer", ""): v for k, v in base.items()}
    assert set(plain) == set(before)
    changed = [k for k in before if not torch.equal(before[k], plain[k])]
    assert changed == []                    # vision tower, projector, base weights bit-identical
    assert any(k.startswith("model.visual.") for k in before)
    assert all(".language_model." in k for k in lora)
    assert any(v.abs().sum() > 0 for k, v in lora.items() if "lora_B" in k)  # B starts at zero


def test_training_off_a_terminal_writes_whole_progress_lines(demos, checkpoint, tmp_path, capsys,
                                                              monkeypatch):
    from showharness_drake import progress_bar
    monkeypatch.setattr(progress_bar, "LOG_EVERY_S", 0.0)    # a line per step, as in a long run
    train(tiny_config(checkpoint, [demos], tmp_path / "run", max_steps=2))
    # Whole lines (transformers' own "Loading weights" bar is not ours).
    lines = capsys.readouterr().err.split("\n")
    assert any(line.startswith("train 1/2 steps  loss=") for line in lines)
    assert any(line.startswith("train 2/2 steps  loss=") for line in lines)
    assert not [line for line in lines if "train " in line and "\r" in line]


def test_the_tiny_vision_tower_takes_its_depth_width_and_patch_size(demos, tmp_path):
    """Patches of 8 px give four times the 16 px default's tokens per view, and
    the image processor cuts the patches the tower was built for."""
    dataset = load_dataset([demos])
    sample = dataset.samples[3]
    tokens = {}
    for patch in (16, 8):
        folder = tiny_checkpoint(tmp_path / f"p{patch}", vision_depth=2, vision_hidden=64,
                                 patch_size=patch)
        vision = json.loads((folder / "config.json").read_text())["vision_config"]
        assert (vision["depth"], vision["hidden_size"], vision["patch_size"]) == (2, 64, patch)
        processor = load_processor(folder, 128)
        encoded = encode_sample(processor, sample, dataset.actions)
        tokens[patch] = int(encoded["mm_token_type_ids"].sum())
        with torch.no_grad():
            logits = load_base_model(folder).eval()(
                **collate([encoded], processor.pad_token_id)).logits
        assert torch.isfinite(logits).all()
    assert tokens == {16: 2 * 16, 8: 2 * 64}              # two 128 px views
    with pytest.raises(ValueError, match="vision_hidden"):
        tiny_checkpoint(tmp_path / "odd", vision_hidden=40)


def _time_steps(model) -> list[torch.Tensor]:
    """softplus(dt_bias) of every Gated DeltaNet layer: each head's decay per
    token is exp(-A * dt)."""
    from transformers.models.qwen3_5.modeling_qwen3_5 import Qwen3_5GatedDeltaNet
    return [torch.nn.functional.softplus(m.dt_bias.detach()) for m in model.modules()
            if isinstance(m, Qwen3_5GatedDeltaNet)]


def test_the_tiny_checkpoint_starts_its_linear_attention_decays_as_mamba_2(checkpoint, tmp_path):
    """Loaded back from the folder, every linear-attention layer's time step
    lies in Mamba-2's log-uniform range, spread across heads; transformers'
    own init (dt_bias = 1, softplus 1.31) forgets within a token or two."""
    steps = _time_steps(load_base_model(checkpoint))
    assert len(steps) == 3                                  # 3 of the 4 layers are linear attention
    everything = torch.cat(steps)
    assert DT_RANGE[0] * 0.999 <= float(everything.min()) and float(everything.max()) <= DT_RANGE[1] * 1.001
    assert float(everything.max() / everything.min()) > 3   # drawn per head, not one value
    plain = _time_steps(load_base_model(tiny_checkpoint(tmp_path / "plain", mamba_dt_init=False)))
    assert all(torch.allclose(t, torch.nn.functional.softplus(torch.ones(1))) for t in plain)
    one_to_one = load_base_model(tiny_checkpoint(tmp_path / "half", full_attention_every=2))
    assert one_to_one.config.text_config.layer_types == ["linear_attention", "full_attention"] * 2


def test_gradient_clipping_bounds_the_update_of_a_huge_loss_batch(demos, checkpoint, tmp_path):
    """One step on a batch whose loss is 10^4 times an ordinary one: clipped,
    the gradient the optimizer sees has norm max_grad_norm and plain SGD moves
    the weights by at most lr * max_grad_norm; unclipped, by lr * its norm."""
    dataset = load_dataset([demos])
    processor = load_processor(checkpoint, 64)
    batch = collate([encode_sample(processor, s, dataset.actions) for s in dataset.samples[:4]],
                    processor.pad_token_id)
    moved, norms = {}, {}
    for max_norm in (1.0, 0.0):
        torch.manual_seed(0)
        model = add_lora(load_base_model(checkpoint), 8, 16, 0.0, ["lm_head"])
        params = [p for p in model.parameters() if p.requires_grad]
        before = torch.cat([p.detach().flatten().clone() for p in params])
        (model(**batch).loss * 1e4).backward()
        optimizer = torch.optim.SGD(params, lr=0.1)
        norms[max_norm] = clipped_step(model, optimizer, max_norm)
        seen = torch.linalg.vector_norm(torch.cat([p.grad.flatten() for p in params]))
        assert float(seen) == pytest.approx(max_norm or norms[max_norm], rel=1e-4)
        moved[max_norm] = float(torch.linalg.vector_norm(torch.cat([p.detach().flatten() for p in params]) - before))
    assert norms[1.0] == pytest.approx(norms[0.0], rel=1e-5) and norms[0.0] > 100
    assert moved[1.0] == pytest.approx(0.1 * 1.0, rel=1e-3)
    assert moved[0.0] == pytest.approx(0.1 * norms[0.0], rel=1e-3)
    # The loop clips by its config and logs each step's norm before clipping.
    train(tiny_config(checkpoint, [demos], tmp_path / "run", max_steps=2, max_grad_norm=0.5))
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["grad_norm"] > 0 for r in rows if "grad_norm" in r] == [True, True]


def test_vision_pretraining_lowers_its_loss_and_changes_only_the_vision_tower(demos, checkpoint, tmp_path):
    """Regressing the tool's recorded position from a handful of steps' views:
    the loss falls, and the written checkpoint differs from its base in the
    vision tower and projector alone."""
    from showharness_drake.data.episodes import find_episodes
    from ft_vision_pretrain import ViewTarget, pretrain_vision
    episode = find_episodes(demos)[0]
    items = [ViewTarget(tuple(episode.frame_path(row, v) for v in ("agentview", "wrist")),
                        tuple(row["ee_pose"][:3]), "e0") for row in episode.steps[::3][:8]]
    rows = pretrain_vision(checkpoint, tmp_path / "pretrained", items, image_size=64, epochs=12,
                           learning_rate=3e-3, batch_size=4, holdout_fraction=0.0, log=lambda _: None)
    losses = [r["train_loss"] for r in rows]
    print("vision pretraining losses:", [round(x, 3) for x in losses])
    assert losses[-1] < 0.5 * losses[0], losses
    before = load_base_model(checkpoint).state_dict()
    after = load_base_model(tmp_path / "pretrained").state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith("model.visual.") for k in changed)
    assert any(k.startswith("model.visual.merger.") for k in changed)    # the projector too
    assert load_processor(tmp_path / "pretrained", 64).tokenizer.chat_template   # a whole checkpoint
    with pytest.raises(ValueError, match="same number of views"):
        pretrain_vision(checkpoint, tmp_path / "x", items[:2] + [ViewTarget(items[0].images, (1.0,), "e")],
                        image_size=64, epochs=1)


def test_vision_pretraining_reports_each_values_error_in_its_units_and_clips(demos, checkpoint, tmp_path):
    """held_out_rms is each target value's held-out error in the targets' units:
    divided by the (clipped) training targets' spread, its mean square is the
    held-out loss. With target_clip the spread is the clipped targets'."""
    from showharness_drake.data.episodes import find_episodes
    from showharness_drake.train.samples import split_by_episode
    from ft_vision_pretrain import ViewTarget, pretrain_vision
    episode = find_episodes(demos)[0]
    rows = episode.steps[::2][:12]
    tool = torch.tensor([row["ee_pose"][:3] for row in rows])
    # The tool's offset from its mean position: several cm, so a 2 cm clip bites.
    items = [ViewTarget(tuple(episode.frame_path(row, v) for v in ("agentview", "wrist")),
                        tuple(xyz.tolist()), f"e{k // 2}")
             for k, (row, xyz) in enumerate(zip(rows, tool - tool.mean(0)))]
    train_items, _ = split_by_episode(items, 0.25, 0)
    for clip in (None, 0.02):
        values = torch.tensor([i.target for i in train_items])
        if clip is not None:
            assert bool((values.abs() > clip).any())
            values = values.clamp(-clip, clip)
        assert values.std(0).min() > 1e-4          # every value varies
        rows = pretrain_vision(checkpoint, tmp_path / f"p{clip}", items, image_size=64, epochs=2,
                               batch_size=4, holdout_fraction=0.25, target_clip=clip,
                               log=lambda _: None)
        rms = torch.tensor(rows[-1]["held_out_rms"])
        assert rms.shape == (3,) and bool(torch.isfinite(rms).all())
        relative = ((rms / values.std(0)) ** 2).mean()
        assert float(relative) == pytest.approx(rows[-1]["held_out_loss"], rel=1e-3)
        written = json.loads((tmp_path / f"p{clip}" / "vision_pretrain.json").read_text())
        assert written["target_clip"] == clip
    with pytest.raises(ValueError, match="target_clip must be positive"):
        pretrain_vision(checkpoint, tmp_path / "x", items, image_size=64, epochs=1, target_clip=0.0)


def test_on_a_qwen3_5_2b_shaped_model_about_three_percent_is_trainable():
    with torch.device("meta"):
        model = Qwen3_5ForConditionalGeneration(qwen3_5_2b_config())
        trainable, total = parameter_counts(add_lora(model, 64, 128, 0.05))
    print(f"Qwen3.5-2B shape: {trainable:,} of {total:,} trainable ({100 * trainable / total:.2f} %)")
    assert 1.8e9 < total < 2.6e9
    assert 0.025 < trainable / total < 0.035


def test_a_saved_run_reloads_to_bit_identical_logits(demos, checkpoint, tmp_path):
    out = tmp_path / "run"
    train(tiny_config(checkpoint, [demos], out, max_steps=2))
    dataset = load_dataset([demos])
    processor = load_processor(out, 64)
    batch = collate([encode_sample(processor, s, dataset.actions) for s in dataset.samples[:2]],
                    processor.pad_token_id)
    first = PeftModel.from_pretrained(load_base_model(checkpoint), out).eval()
    second = PeftModel.from_pretrained(load_base_model(checkpoint), out).eval()
    with torch.no_grad():
        a, b = first(**batch).logits, second(**batch).logits
        untrained = add_lora(load_base_model(checkpoint), 8, 16, 0.0).eval()(**batch).logits
    assert torch.equal(a, b)
    assert not torch.equal(a, untrained)     # the adapter was loaded, not ignored


class Interrupt(Exception):
    pass


def test_an_interrupted_run_resumes_from_its_checkpoint_step(demos, checkpoint, tmp_path):
    straight = tmp_path / "straight"
    train(tiny_config(checkpoint, [demos], straight, max_steps=4, save_steps=1))

    resumed = tmp_path / "resumed"
    config = tiny_config(checkpoint, [demos], resumed, max_steps=4, save_steps=1)

    def stop(row):
        if row["step"] == 2:
            raise Interrupt
    with pytest.raises(Interrupt):
        train(config, on_step=stop)
    with pytest.raises(ValueError, match="already holds a run; pass --resume"):
        train(config)
    lines = []
    result = train(config, resume=True, log=lines.append)
    assert any("resumed from" in line and "at step 2 of 4" in line for line in lines)
    assert result.steps == 4
    steps = [json.loads(line)["step"] for line in (resumed / "metrics.jsonl").read_text().splitlines()
             if "loss" in json.loads(line) and "token_accuracy" not in json.loads(line)]
    assert steps == [1, 2, 3, 4]
    # The same batches, RNG and optimizer state: the resumed run ends where
    # the uninterrupted one did.
    from safetensors.torch import load_file
    a = load_file(straight / "adapter_model.safetensors")
    b = load_file(resumed / "adapter_model.safetensors")
    assert a.keys() == b.keys()
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)
    for name in ("ft_config.json", "manifest.json", "train_config.yaml", "loss_curve.png"):
        assert (resumed / name).is_file()


def test_scoring_always_returns_an_allowed_unit_even_from_a_model_that_prefers_prose(demos, checkpoint):
    dataset = load_dataset([demos])
    processor = load_processor(checkpoint, 64)
    model = load_base_model(checkpoint).eval()
    prose = processor.tokenizer("the", add_special_tokens=False)["input_ids"][0]

    def prefer_prose(module, inputs, logits):
        logits[..., prose] += 100.0           # greedy decoding would only ever write "the"
        return logits
    model.lm_head.register_forward_hook(prefer_prose)
    for sample in (dataset.samples[0], dataset.samples[7], dataset.samples[-1]):
        prompt = processor.encode_prompt(sample.messages(dataset.actions, False),
                                         [__import__("cv2").imread(str(p))[..., ::-1] for p in sample.images])
        with torch.no_grad():
            assert int(model(input_ids=prompt["input_ids"][None],
                             mm_token_type_ids=prompt["mm_token_type_ids"][None],
                             pixel_values=prompt["pixel_values"],
                             image_grid_thw=prompt["image_grid_thw"]).logits[0, -1].argmax()) == prose
        scores = score_units(model, processor, prompt, dataset.actions)
        probs = probabilities(scores)
        assert set(probs) == set(dataset.actions)
        assert abs(sum(probs.values()) - 1) < 1e-6
        # Each score is the model's log-likelihood of the unit's answer tokens,
        # as a plain forward pass over prompt + answer (the training layout) gives it.
        for unit in ("MV_FWD", "GRASP", "DONE"):
            answer = torch.tensor(processor.answer_ids(unit))
            ids = torch.cat([prompt["input_ids"], answer])
            with torch.no_grad():
                logits = model(input_ids=ids[None], pixel_values=prompt["pixel_values"],
                               image_grid_thw=prompt["image_grid_thw"],
                               mm_token_type_ids=torch.cat([prompt["mm_token_type_ids"],
                                                            torch.zeros_like(answer)])[None]).logits[0]
            log_probs = torch.log_softmax(logits.float(), -1)
            start = prompt["input_ids"].numel() - 1
            full = sum(float(log_probs[start + k, t]) for k, t in enumerate(answer.tolist()))
            assert abs(scores[unit] - full) < 1e-3


def test_greedy_decoding_within_the_units_trie_returns_a_unit_and_follows_the_model(demos, checkpoint):
    dataset = load_dataset([demos])
    processor = load_processor(checkpoint, 64)
    model = load_base_model(checkpoint).eval()
    sample = dataset.samples[4]
    from showharness_drake.data.episodes import read_rgb
    prompt = processor.encode_prompt(sample.messages(dataset.actions, False),
                                     [read_rgb(p) for p in sample.images])
    favoured = {}

    def boost(module, inputs, logits):
        for token in favoured.get("ids", ()):
            logits[..., token] += 50.0
        return logits
    model.lm_head.register_forward_hook(boost)
    favoured["ids"] = processor.tokenizer("the", add_special_tokens=False)["input_ids"]
    unit, token_probs = greedy_trie(model, processor, prompt, dataset.actions)
    assert unit in dataset.actions and all(0 < p <= 1 for p in token_probs)
    assert len(token_probs) == len(processor.answer_ids(unit))
    for wanted in ("RELEASE", "MV_LEFT"):        # a model that wants this unit's tokens gets it
        favoured["ids"] = processor.answer_ids(wanted)
        assert greedy_trie(model, processor, prompt, dataset.actions)[0] == wanted

