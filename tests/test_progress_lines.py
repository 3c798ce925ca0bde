"""Long work shows progress (docs/reliability.md, "The command line a script and
a newcomer can trust"): a bar on a terminal; off one (a log, CI) whole lines and
no carriage-return redraws. eval and collect write one line per finished trial
naming task, condition, policy and outcome; train and dataset export a line
every LOG_EVERY_S seconds; analyze names each stage as it starts."""

import io

import pytest

from showharness_drake import progress_bar as bars
from showharness_drake.cli import main
from showharness_drake.eval.progress import Progress


class Terminal(io.StringIO):
    def isatty(self):
        return True


ROWS = [
    {"task": "block_to_plate", "condition": "default", "policy": "oracle", "success": True,
     "reason": "success", "steps": 33},
    {"task": "banana_to_plate", "condition": "lighting", "policy": "random", "success": False,
     "reason": "step_cap", "steps": 50},
    {"task": "block_to_plate", "condition": "default", "policy": "vlm:gemini", "success": False,
     "reason": "error", "error_kind": "infrastructure", "steps": None},
    {"task": "block_to_plate", "condition": "default", "policy": "scripted:DONE",
     "success": False, "reason": "done", "steps": 1},
]


def test_off_a_terminal_eval_writes_one_line_per_trial_naming_it():
    log = io.StringIO()
    progress = Progress(len(ROWS) + 1, 1, 1, True, stream=log)    # one trial reused
    for row in ROWS:
        progress.add(row)
        progress.show()              # between rows: no redraw in a log
    progress.finish()
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) == len(ROWS)
    assert lines[0].startswith("eval 2/5 trials  block_to_plate [default]  oracle  success in 33 steps  "
                               "2 successes  elapsed ")
    assert lines[1].startswith("eval 3/5 trials  banana_to_plate [lighting]  random  step_cap in 50 steps")
    assert lines[2].startswith("eval 4/5 trials  block_to_plate [default]  vlm:gemini  "
                               "error (infrastructure)  2 successes  1 errors  elapsed ")
    assert lines[3].startswith("eval 5/5 trials  block_to_plate [default]  scripted:DONE  done in 1 step  ")
    assert lines[3].endswith("ETA 0:00")


def test_on_a_terminal_eval_keeps_its_redrawn_bar():
    tty = Terminal()
    progress = Progress(2, 0, 0, True, stream=tty)
    progress.add(ROWS[0])
    progress.finish()
    assert "\r" in tty.getvalue() and "eval 1/2 trials  1 successes" in tty.getvalue()
    quiet = io.StringIO()
    progress = Progress(2, 0, 0, False, stream=quiet)
    progress.add(ROWS[0])
    progress.finish()
    assert quiet.getvalue() == ""


def test_log_lines_are_whole_lines_and_quick_work_adds_none():
    log = io.StringIO()
    bar = bars.progress_bar(total=4, desc="train", unit="step", stream=log, every_s=0)
    for _ in range(4):
        bar.set_postfix(loss="0.5000")
        bar.update(1)
    bar.write("epoch 1.00: held-out token accuracy 50.0 %")
    bar.close()
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue()
    assert lines[0].startswith("train 1/4 steps  loss=0.5000  elapsed 0:00  ETA ")
    assert lines[3].startswith("train 4/4 steps") and lines[4].startswith("epoch 1.00")
    assert lines[5].startswith("train 4/4 steps")       # the closing line
    quick = io.StringIO()
    assert list(bars.progress_bar(range(3), desc="export", unit="episode", stream=quick,
                                  every_s=60)) == [0, 1, 2]
    assert quick.getvalue() == ""
    tty = Terminal()
    assert list(bars.progress_bar(range(3), desc="export", unit="episode", stream=tty)) == [0, 1, 2]
    assert "\r" in tty.getvalue() and "3/3" in tty.getvalue()


def test_collect_off_a_terminal_names_each_finished_episode(tmp_path, capsys):
    assert main(["dataset", "collect", "--policy", "scripted:DONE", "--episodes", "2",
                 "--keep-failed", "--out", str(tmp_path / "data")]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err
    for n in (1, 2):
        assert f"collect {n}/2 episodes  block_to_plate [default]  scripted:DONE  done in 1 step  " in err


def test_analyze_names_each_stage_as_it_starts(tmp_path, capsys):
    assert main(["analyze", "--checks", "gripper", "--out", str(tmp_path / "report")]) == 0
    out = capsys.readouterr().out.splitlines()
    start = out.index("analyze 1/1: gripper [franka]: the finger servo opening, and the force "
                      "it holds a sphere with ...")
    assert out[start + 1].startswith("PASS gripper [franka]")


@pytest.mark.parametrize("fmt", ["lerobot", "sft", "showharness-rollouts"])
def test_dataset_export_says_each_stage_and_counts_the_episodes(tmp_path, capsys, monkeypatch,
                                                                  fmt):
    source = tmp_path / "episodes"
    for seed in (0, 1):
        assert main(["sim", "--policy", "scripted", "--tokens", "MV_UP", "DONE", "--seed",
                     str(seed), "--out", str(source / f"seed{seed}")]) == 1
    capsys.readouterr()
    monkeypatch.setattr(bars, "LOG_EVERY_S", 0.0)
    out = tmp_path / ("out.jsonl" if fmt == "sft" else "out")
    assert main(["dataset", "export", str(source), "--format", fmt, "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err
    lines = err.splitlines()
    assert lines[0] == f"export: reading the episodes in {source} ..."
    assert lines[1].startswith(f"export {fmt} -> {out} 1/2 episodes  elapsed ")
    assert lines[-1].startswith(f"export {fmt} -> {out} 2/2 episodes  elapsed ")


def test_a_quick_stage_says_nothing_and_a_long_one_is_announced():
    import time
    quick, slow = io.StringIO(), io.StringIO()
    with bars.stage("reading ...", stream=quick, after_s=5):
        pass
    with bars.stage("reading ...", stream=slow, after_s=0.05):
        time.sleep(0.5)
    assert quick.getvalue() == "" and slow.getvalue() == "reading ...\n"
