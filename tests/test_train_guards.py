"""Training's guards: every hyperparameter in its range before anything loads,
a stop at the first non-finite loss, gradient or weight with nothing
non-finite written, and --resume only under the run's recorded settings and
data (or with --accept-changes, recorded)."""

import json
import math
import shutil

import pytest
from ft_helpers import record_demos, tiny_checkpoint, tiny_config

import torch  # noqa: E402  (ft_helpers pins one thread first)
from safetensors.torch import load_file

import showharness_drake.train.loop as loop
from showharness_drake.cli import main
from showharness_drake.train.config import load_config
from showharness_drake.train.loop import DivergedError, TrainError, train


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    return record_demos(load_scenario(DEFAULT_SCENARIO), tmp_path_factory.mktemp("demos"), [0, 1])


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return tiny_checkpoint(tmp_path_factory.mktemp("tiny"))


# Slips a range must catch: zero, negative, absurdly large, not a number, and
# a float where a count is meant.
OUT_OF_RANGE = [
    ("learning_rate", "1e30"), ("learning_rate", "0"), ("learning_rate", "-1e-4"),
    ("learning_rate", "nan"), ("learning_rate", "inf"), ("learning_rate", "0.5"),
    ("epochs", "0"), ("epochs", "-3"), ("epochs", "nan"), ("epochs", "1e9"),
    ("max_steps", "-1"), ("max_steps", "100000000000"),
    ("warmup_ratio", "-0.1"), ("warmup_ratio", "1"), ("warmup_ratio", "nan"),
    ("weight_decay", "-0.01"), ("weight_decay", "5"), ("weight_decay", "nan"),
    ("max_grad_norm", "-1"), ("max_grad_norm", "1e9"), ("max_grad_norm", "nan"),
    ("batch_size", "0"), ("batch_size", "-4"), ("batch_size", "100000"),
    ("grad_accum", "0"), ("grad_accum", "1000000"),
    ("lora_rank", "0"), ("lora_rank", "-8"), ("lora_rank", "100000"),
    ("lora_alpha", "0"), ("lora_alpha", "1000000"),
    ("lora_dropout", "-0.1"), ("lora_dropout", "1"), ("lora_dropout", "nan"),
    ("image_size", "0"), ("image_size", "-64"), ("image_size", "100"), ("image_size", "65536"),
    ("history_length", "-1"), ("history_length", "1000"),
    ("holdout_fraction", "-0.5"), ("holdout_fraction", "1"), ("holdout_fraction", "nan"),
    ("save_steps", "0"), ("keep_checkpoints", "0"),
    ("seed", "-1"), ("seed", "4294967296"),
    ("device", "gpu"), ("device", "cuda:x"),
]


@pytest.mark.parametrize("field,value", OUT_OF_RANGE)
def test_an_out_of_range_hyperparameter_is_refused_before_anything_loads(field, value, tmp_path, capsys):
    out = tmp_path / "run"
    common = ["--data", str(tmp_path / "no_data"), "--model", str(tmp_path / "no_model"), "--out", str(out)]
    assert main(["train", f"--{field.replace('_', '-')}={value}"] + common) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: train.{field}: ") and err.count("\n") == 1, err
    # The same value from a YAML config (a count given as a float is a type error there).
    config = tmp_path / "train.yaml"
    config.write_text(f"{field}: {value if value not in ('nan', 'inf') else '.' + value}\n")
    assert main(["train", "--config", str(config)] + common) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: train.{field}: ") and err.count("\n") == 1, err
    assert not out.exists()                  # refused before the data, the model or the folder


def test_the_ranges_admit_the_recipes_in_use():
    for values in ({}, {"learning_rate": 0.1, "epochs": 40.0, "max_grad_norm": 0.0, "image_size": 32,
                        "warmup_ratio": 0.0, "seed": 2**32 - 1, "history_length": 0, "max_steps": 0},
                   {"learning_rate": 5e-3, "batch_size": 1, "grad_accum": 1, "lora_rank": 1,
                    "lora_alpha": 1, "device": "cuda:1"}):
        load_config(None, values)


def test_learning_rate_1e30_on_a_tiny_model_is_refused_and_writes_nothing(demos, checkpoint, tmp_path,
                                                                          capsys):
    out = tmp_path / "run"
    assert main(["train", "--data", str(demos), "--model", str(checkpoint), "--out", str(out),
                 "--learning-rate", "1e30", "--max-steps", "3", "--image-size", "64"]) == 2
    err = capsys.readouterr().err
    assert err == "error: train.learning_rate: must be in (0, 0.1], got 1e+30\n"
    assert not out.exists()
    with pytest.raises(ValueError, match="train.learning_rate"):     # the API checks too
        train(tiny_config(checkpoint, [demos], out, learning_rate=1e30))
    assert not out.exists()


def _inject(monkeypatch, what: str, armed: dict) -> None:
    """Once `armed["on"]`, make the loss, a gradient or (after the optimizer
    step) a weight non-finite: what a diverging run does at some step."""
    real_add_lora, real_step = loop.add_lora, loop.clipped_step

    def add_lora(*args, **kwargs):
        model = real_add_lora(*args, **kwargs)
        lora = next(p for n, p in model.named_parameters() if "lora_B" in n)
        if what == "loss":
            model.base_model.model.lm_head.register_forward_hook(
                lambda module, inputs, logits: logits * math.nan if armed["on"] else logits)
        elif what == "gradient":
            lora.register_hook(lambda grad: grad * math.inf if armed["on"] else grad)
        armed["lora"] = lora
        return model

    def clipped_step(model, optimizer, max_grad_norm):
        norm = real_step(model, optimizer, max_grad_norm)
        if what == "weight" and armed["on"]:
            with torch.no_grad():
                armed["lora"].fill_(math.inf)
        return norm
    monkeypatch.setattr(loop, "add_lora", add_lora)
    monkeypatch.setattr(loop, "clipped_step", clipped_step)


@pytest.mark.parametrize("what,said", [("loss", "the loss of micro-batch 1 is nan"),
                                       ("gradient", "the gradients' global norm is (nan|inf)"),
                                       ("weight", r"1 tensor\(s\) to be saved hold inf or NaN")])
def test_a_non_finite_value_stops_training_at_its_step_and_keeps_the_good_checkpoints(
        what, said, demos, checkpoint, tmp_path, monkeypatch):
    armed = {"on": False}
    _inject(monkeypatch, what, armed)
    out = tmp_path / "run"
    config = tiny_config(checkpoint, [demos], out, max_steps=5, save_steps=1, keep_checkpoints=3)

    def arm(row):
        armed["on"] = row["step"] == 2           # step 3 goes wrong
    with pytest.raises(DivergedError, match=f"training stopped at step 3 of 5: {said}") as caught:
        train(config, on_step=arm)
    assert "step-2, is kept" in str(caught.value) and "--learning-rate (now 0.0001)" in str(caught.value)
    assert not (out / "adapter_model.safetensors").exists()
    saved = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert saved == ["step-1", "step-2"]                   # nothing of step 3, not even partial
    for name in saved:
        tensors = load_file(out / "checkpoints" / name / "adapter_model.safetensors")
        assert tensors and all(torch.isfinite(t).all() for t in tensors.values())
        state = torch.load(out / "checkpoints" / name / "trainer_state.pt", weights_only=False)
        moments = [t for s in state["optimizer"]["state"].values() for t in s.values()]
        assert all(torch.isfinite(t).all() for t in moments)
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows if "lr" in r] == [1, 2]
    assert all(math.isfinite(r["loss"]) and math.isfinite(r["grad_norm"]) for r in rows if "lr" in r)


def test_the_command_says_where_training_diverged_and_exits_1(demos, checkpoint, tmp_path, monkeypatch,
                                                              capsys):
    armed = {"on": False}
    _inject(monkeypatch, "loss", armed)
    calls = {"n": 0}
    real = loop.require_finite_loss

    def count(value, micro, episodes):          # one micro-batch per step here: arm at step 2
        calls["n"] += 1
        armed["on"] = calls["n"] >= 2
        return real(value, micro, episodes)
    monkeypatch.setattr(loop, "require_finite_loss", count)
    out = tmp_path / "run"
    code = main(["train", "--data", str(demos), "--model", str(checkpoint), "--out", str(out),
                 "--max-steps", "4", "--save-steps", "1", "--image-size", "64", "--batch-size", "4",
                 "--grad-accum", "1", "--lora-rank", "4", "--lora-alpha", "8", "--holdout-fraction", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert err[-1].startswith("error: training stopped at step 3 of 4: the loss of micro-batch 1 is nan")
    assert not (out / "adapter_model.safetensors").exists()
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["step-1", "step-2"]


class Interrupt(Exception):
    pass


@pytest.fixture(scope="module")
def interrupted(demos, checkpoint, tmp_path_factory):
    """A run stopped after step 2 of 4, checkpoints at every step."""
    out = tmp_path_factory.mktemp("interrupted") / "run"

    def stop(row):
        if row["step"] == 2:
            raise Interrupt
    with pytest.raises(Interrupt):
        train(tiny_config(checkpoint, [demos], out, max_steps=4, save_steps=1), on_step=stop)
    return out


def _files(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _fewer_episodes(demos, tmp_path):
    other = tmp_path / demos.name
    shutil.copytree(demos, other)
    shutil.rmtree(other / "seed1")
    return [str(other)]


# Each changes what the resumed optimizer computes.
CHANGES = [("learning_rate", 1e-3), ("max_steps", 6), ("epochs", 2.0), ("warmup_ratio", 0.0),
           ("weight_decay", 0.01), ("max_grad_norm", 0.5), ("batch_size", 2), ("grad_accum", 4),
           ("lora_rank", 4), ("lora_alpha", 32), ("lora_dropout", 0.1), ("image_size", 32),
           ("history_length", 3), ("holdout_fraction", 0.0), ("seed", 1), ("bf16", False),
           ("successful_only", False), ("modules_to_save", ["lm_head"]), ("data", None)]


@pytest.mark.parametrize("field,value", CHANGES)
def test_resume_refuses_other_settings_or_data_and_names_them(field, value, interrupted, demos, checkpoint,
                                                               tmp_path):
    if field == "data":
        value = _fewer_episodes(demos, tmp_path)
    before = _files(interrupted)
    settings = dict(data=[demos], max_steps=4, save_steps=1)
    settings[field] = value
    config = tiny_config(checkpoint, settings.pop("data"), interrupted, **settings)
    with pytest.raises(TrainError) as caught:
        train(config, resume=True)
    message = str(caught.value)
    assert message.startswith(f"--resume: {interrupted} was trained with other settings: {field}")
    assert "another --out" in message and "--accept-changes" in message and "\n" not in message
    if field == "data":
        assert "its samples differ: fingerprint" in message
    assert _files(interrupted) == before             # nothing touched


def test_resume_with_accept_changes_continues_and_records_each_change(interrupted, demos, checkpoint,
                                                                      tmp_path):
    out = tmp_path / "run"
    shutil.copytree(interrupted, out)
    data = _fewer_episodes(demos, tmp_path)
    lines = []
    config = tiny_config(checkpoint, data, out, max_steps=4, save_steps=1, learning_rate=1e-3)
    result = train(config, resume=True, accept_changes=True, log=lines.append)
    assert result.steps == 4
    assert any(line.startswith("resuming with changed settings") and "learning_rate 0.0001 -> 0.001" in line
               and "data (its samples differ" in line for line in lines)
    (record,) = [json.loads(line) for line in (out / "resumes.jsonl").read_text().splitlines()]
    assert record["step"] == 2 and record["accepted_changes"] is True
    assert record["changes"]["learning_rate"] == {"was": 1e-4, "now": 1e-3}
    assert record["changes"]["data"] == {"was": [str(demos)], "now": data}
    was, now = record["changes"]["data_fingerprint"]["was"], record["changes"]["data_fingerprint"]["now"]
    assert was != now and json.loads((out / "manifest.json").read_text())["fingerprint"] == now
    assert "learning_rate: 0.001" in (out / "train_config.yaml").read_text()
    # The run now records the new settings: the same command resumes without a word.
    train(config, resume=True)
    assert len((out / "resumes.jsonl").read_text().splitlines()) == 2


def test_resume_says_and_records_what_changes_nothing_it_computes(interrupted, demos, checkpoint, tmp_path):
    """The same samples from a moved folder, another checkpoint period: said,
    recorded, not refused; the run ends where the unmoved one would."""
    out = tmp_path / "run"
    shutil.copytree(interrupted, out)
    moved = tmp_path / "moved" / demos.name
    shutil.copytree(demos, moved)
    lines = []
    train(tiny_config(checkpoint, [moved], out, max_steps=4, save_steps=2, keep_checkpoints=3),
          resume=True, log=lines.append)
    assert any(line.startswith("resuming with") and "save_steps 1 -> 2" in line and "keep_checkpoints 2 -> 3"
               in line and str(moved) in line and "(the same optimization)" in line for line in lines)
    assert not any("changed settings" in line for line in lines)
    (record,) = [json.loads(line) for line in (out / "resumes.jsonl").read_text().splitlines()]
    assert record["accepted_changes"] is False and "data_fingerprint" not in record["changes"]
    assert set(record["changes"]) == {"out", "data", "save_steps", "keep_checkpoints"}


def test_the_resume_rule_on_the_command_line(interrupted, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(interrupted, out)
    recorded = ["train", "--config", str(out / "train_config.yaml"), "--out", str(out), "--resume"]
    assert main(recorded + ["--learning-rate", "0.001", "--lora-rank", "4"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --resume: {out} was trained with other settings: learning_rate "
                          "0.0001 -> 0.001; lora_rank 8 -> 4;") and err.count("\n") == 1
    assert main(["train", "--config", str(out / "train_config.yaml"), "--accept-changes",
                 "--out", str(tmp_path / "new")]) == 2
    assert capsys.readouterr().err == "error: --accept-changes: only goes with --resume\n"
    assert main(recorded + ["--learning-rate", "0.001", "--accept-changes"]) == 0, capsys.readouterr().err
    assert "trained 4 steps" in capsys.readouterr().out
    assert "learning_rate" in json.loads((out / "resumes.jsonl").read_text())["changes"]
