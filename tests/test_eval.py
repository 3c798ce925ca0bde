"""The evaluation runner: real episodes (short scripted ones), resume, workers, report."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import pytest

from showharness_drake.cli import main
from showharness_drake.data.episodes import read_metadata
from showharness_drake.eval import (Cell, EvalError, read_results, run_suite, suite_cells, summary,
                                    trial_seed, write_report)
from showharness_drake.eval.columns import parse_policy
from showharness_drake.eval.suites import SUITES, check_condition
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.tasks.registry import TASKS

UP, DOWN = "scripted:MV_UP,DONE", "scripted:MV_DOWN,DONE"
CELLS = [Cell("block_to_plate")]


def _run(out, policies=(UP, DOWN), trials=2, seed=0, workers=1, **kw):
    return run_suite(CELLS, list(policies), trials=trials, seed=seed, workers=workers, out=out,
                     scenario_path=DEFAULT_SCENARIO, progress=False, **kw)


def _same(row):
    """A row without what differs from run to run."""
    return {k: v for k, v in row.items() if k != "wall_time"}


@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval") / "run"
    rows = _run(out)
    write_report(rows, out)
    return out, rows


def test_rows_seeds_and_episode_folders(base_run):
    out, rows = base_run
    assert [(r["policy"], r["trial"]) for r in rows] == [(UP, 0), (UP, 1), (DOWN, 0), (DOWN, 1)]
    assert [_same(r) for r in rows] == [_same(r) for r in read_results(out / "results.jsonl")]
    for r in rows:
        assert r["task"] == "block_to_plate" and r["condition"] == "default"
        assert r["success"] is False and r["reason"] == "done" and r["steps"] == 2
        assert (r["invalid_answers"], r["tokens"], r["cost_usd"]) == (0, 0, None)
        assert r["sim_time"] > 0 and r["wall_time"] > 0
        meta = read_metadata(out / r["episode"])
        assert meta["status"] == "finished" and meta["seed"] == r["seed"]
    assert rows[0]["episode"] == "episodes/scripted-MV_UP-DONE/block_to_plate/default/trial_00"
    # Every policy meets the same placements; seeds differ between trials and are pinned.
    assert [r["seed"] for r in rows[:2]] == [r["seed"] for r in rows[2:]]
    assert rows[0]["seed"] != rows[1]["seed"]
    assert rows[0]["seed"] == trial_seed(0, "block_to_plate", "default", 0) == 924025320
    # Visual conditions replay the default scenes; the others get their own.
    assert trial_seed(0, "block_to_plate", "lighting", 0) == 924025320
    assert trial_seed(0, "block_to_plate", "diagonal_moves", 0) == 924025320
    assert trial_seed(0, "block_to_plate", "shift_s3", 0) != 924025320
    placements = [read_metadata(out / r["episode"])["placement"]
                  for r in (rows[0], rows[2])]
    assert placements[0] == placements[1]
    assert json.loads((out / "run.json").read_text())["scenario_resolved"] == str(DEFAULT_SCENARIO.resolve())


def test_report_matches_the_rows(base_run):
    out, rows = base_run
    with open(out / "summary.csv") as f:
        table = list(csv.DictReader(f))
    assert [t["task"] for t in table] == ["block_to_plate", "all", "all (% success)"]
    for policy in (UP, DOWN):
        mine = [r for r in rows if r["policy"] == policy]
        assert table[0][policy] == f"{sum(r['success'] for r in mine)}/{len(mine)} (–)" == "0/2 (–)"
    md = (out / "summary.md").read_text()
    assert f"| task | {UP} | {DOWN} |" in md and "| block_to_plate | 0/2 (–) | 0/2 (–) |" in md
    for name in ("success_per_task.png", "steps_per_task.png"):
        image = cv2.imread(str(out / name))
        assert image is not None and image.shape[1] >= 500 and image.shape[0] >= 300
    assert "block_to_plate" in summary(rows) and "trials/min" in summary(rows)


def test_report_of_mixed_rows(tmp_path, monkeypatch):
    """Mean steps count the successful trials only; conditions and held-out tasks are marked."""
    monkeypatch.setitem(TASKS, "held_task", SimpleNamespace(held_out=True))

    def row(policy, task, success, steps, condition="default"):
        return {"policy": policy, "task": task, "condition": condition, "success": success,
                "steps": steps, "reason": "success" if success else "max_steps"}
    rows = [row("a", "block_to_plate", True, 20), row("a", "block_to_plate", True, 24),
            row("a", "block_to_plate", False, 50), row("b", "block_to_plate", False, 50),
            row("b", "block_to_plate", False, 9), row("b", "block_to_plate", True, 30),
            row("a", "held_task", True, 30, "lighting"), row("b", "held_task", False, 50, "lighting")]
    write_report(rows, tmp_path)
    md = (tmp_path / "summary.md").read_text()
    assert "| block_to_plate | 2/3 (22.0) | 1/3 (30.0) |" in md
    assert "| held_task† [lighting] | 1/1 (30.0) | 0/1 (–) |" in md
    assert "| all | 3/4 (24.7) | 1/4 (30.0) |" in md and "| all (% success) | 75.0 | 25.0 |" in md
    assert "held-out" in md
    with open(tmp_path / "summary.csv") as f:
        table = list(csv.DictReader(f))
    assert table[1]["condition"] == "lighting" and table[1]["held_out"] == "1"
    assert cv2.imread(str(tmp_path / "steps_per_task.png")) is not None


def test_resume_reruns_only_what_is_missing(base_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(base_run[0], out)
    results = out / "results.jsonl"
    lines = results.read_text().splitlines()
    # The row of DOWN trial 1 was never written (interrupted), and a row was cut mid-write.
    lost = json.loads(lines[3])
    results.write_text("\n".join(lines[:3]) + "\n" + lines[3][:40])
    (out / lost["episode"] / "stale_marker").write_text("from the interrupted run")
    stamps = {r["episode"]: (out / r["episode"] / "metadata.json").stat().st_mtime_ns
              for r in base_run[1]}

    rows = _run(out)
    assert (rows.ran, rows.reused) == (1, 3)
    assert [_same(r) for r in rows] == [_same(r) for r in base_run[1]]
    on_disk = read_results(results)
    assert len(on_disk) == 4 and len({(r["policy"], r["trial"]) for r in on_disk}) == 4
    assert not (out / lost["episode"] / "stale_marker").exists()
    for episode, stamp in stamps.items():
        changed = (out / episode / "metadata.json").stat().st_mtime_ns != stamp
        assert changed == (episode == lost["episode"])

    # More trials add only the new ones; fewer (or the same) run nothing.
    assert _run(out, trials=3).ran == 2 and len(read_results(results)) == 6
    again = _run(out, trials=2)
    assert again.ran == 0 and [_same(r) for r in again] == [_same(r) for r in base_run[1]]
    # Another seed runs its own trials beside the first seed's.
    other = _run(out, trials=1, seed=1)
    assert other.ran == 2 and other[0]["seed"] == trial_seed(1, "block_to_plate", "default", 0)
    assert other[0]["episode"].endswith("trial_00_seed1") and len(read_results(results)) == 8


def test_two_workers_give_the_same_rows(base_run, tmp_path):
    rows = _run(tmp_path / "par", workers=2)
    assert rows.ran == 4 and rows.workers == 2
    assert [_same(r) for r in rows] == [_same(r) for r in base_run[1]]
    assert len(read_results(tmp_path / "par" / "results.jsonl")) == 4


def test_a_failing_trial_is_an_error_row(tmp_path):
    # A scenario whose fixture has no model file: every trial raises in the station build.
    text = DEFAULT_SCENARIO.read_text()
    ghost = ("directives:\n- add_model:\n    name: ghost\n"
             "    file: package://showharness_models/objects/no_such_model.sdf\n"
             "- add_weld:\n    parent: world\n    child: ghost::ghost\n")
    assert "\ndirectives:\n" in text
    scenario = tmp_path / "broken.yaml"
    scenario.write_text(text.replace("directives:\n", ghost, 1))
    out = tmp_path / "run"
    rows = run_suite(CELLS, [UP], trials=1, seed=0, workers=1, out=out, scenario_path=scenario,
                     progress=False)
    assert rows[0]["reason"] == "error" and rows[0]["success"] is False
    assert "no_such_model" in rows[0]["detail"]
    assert "Traceback" in (out / rows[0]["episode"] / "error.txt").read_text()
    write_report(rows, out)
    assert "1 trial(s) ended in an error" in (out / "summary.md").read_text()


def test_retry_errors_runs_the_error_rows_again(tmp_path):
    # The fixture's model file is missing on the first run and written before the retry.
    ghost_file = tmp_path / "ghost.sdf"
    scenario = tmp_path / "ghostly.yaml"
    scenario.write_text(DEFAULT_SCENARIO.read_text().replace("directives:\n", (
        f"directives:\n- add_model:\n    name: ghost\n    file: file://{ghost_file}\n"
        "- add_weld:\n    parent: world\n    child: ghost::ghost\n"), 1))
    out = tmp_path / "run"
    run = lambda **kw: run_suite(CELLS[:1], [UP], trials=1, seed=0, workers=1, out=out,
                                 scenario_path=scenario, progress=False, **kw)
    assert run()[0]["reason"] == "error"
    ghost_file.write_text('<?xml version="1.0"?><sdf version="1.9"><model name="ghost">'
                          '<link name="ghost"/></model></sdf>')
    kept = run()
    assert kept.ran == 0 and kept[0]["reason"] == "error"       # resuming alone keeps it
    retried = run(retry_errors=True)
    assert retried.ran == 1 and retried[0]["reason"] != "error"
    later = run()
    assert later.ran == 0 and later[0]["reason"] == retried[0]["reason"]
    assert len(read_results(out / "results.jsonl")) == 2


def test_policies_that_would_share_a_folder_are_refused_across_runs(tmp_path):
    profile = (Path(__file__).parents[1] / "diagrams" / "backends" / "ollama.yaml").read_text()
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "b.yaml").write_text(profile)
    (tmp_path / "a_b.yaml").write_text(profile)
    nested, flat = f"vlm:{tmp_path}/a/b.yaml", f"vlm:{tmp_path}/a_b.yaml"
    assert parse_policy(nested).slug == parse_policy(flat).slug
    out = tmp_path / "run"
    with pytest.raises(EvalError, match="share one episode folder"):
        run_suite(CELLS, [nested, flat], 1, 0, 1, out, progress=False)
    run_suite(CELLS, [UP], 1, 0, 1, out, progress=False)
    # Let the earlier run have played `nested` (playing it for real needs a model server).
    run_json = out / "run.json"
    data = json.loads(run_json.read_text())
    data["invocations"][0]["policies"] = [nested]
    run_json.write_text(json.dumps(data))
    with pytest.raises(EvalError, match="from an earlier run"):
        run_suite(CELLS, [flat], 1, 0, 1, out, progress=False)


def test_out_folder_and_input_checks(base_run, tmp_path):
    other = tmp_path / "copy.yaml"
    shutil.copy(DEFAULT_SCENARIO, other)
    with pytest.raises(EvalError, match="never mixed"):
        run_suite(CELLS, [UP], 2, 0, 1, base_run[0], scenario_path=other, progress=False)
    not_eval = tmp_path / "episode"
    not_eval.mkdir()
    (not_eval / "steps.jsonl").write_text("")
    with pytest.raises(EvalError, match="not empty"):
        _run(not_eval)
    with pytest.raises(EvalError, match="unknown task 'juggle'"):
        run_suite([Cell("juggle")], [UP], 1, 0, 1, tmp_path / "x", progress=False)
    with pytest.raises(EvalError, match="fixed layout"):
        run_suite([Cell("spell_show", "shift_s1")], [UP], 1, 0, 1, tmp_path / "x", progress=False)
    with pytest.raises(EvalError, match="unknown condition 'fog'"):
        run_suite([Cell("block_to_plate", "fog")], [UP], 1, 0, 1, tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()
    with pytest.raises(ValueError, match="'fog'"):
        check_condition("fog")


def test_suites():
    cross = suite_cells("cross_task")
    assert len(cross) == 10 and all(c.task in TASKS for c in cross)
    capability = suite_cells("capability")
    assert {c.task for c in capability} >= {
        "block_stacking", "peg_insertion", "carrot_grasp_0", "carrot_grasp_45", "carrot_grasp_90",
        "hidden_block", "spell_show", "put_away_in_order"}
    assert all(c.task in TASKS for c in capability)
    composition = suite_cells("composition")
    assert len(composition) == 10 and set(composition) <= set(capability)
    assert {c.condition for c in composition} == {"default", "diagonal_moves"}
    assert all(c.task.endswith("_to_plate") for c in composition)
    assert suite_cells("smoke") == [Cell("block_to_plate", "default")]
    assert Cell("block_to_plate", "shift_s3") in suite_cells("workspace_shift")
    assert not any(c.condition == "diagonal_moves" for c in suite_cells("cross_env"))
    check_condition("diagonal_moves")
    with pytest.raises(ValueError, match="unknown suite 'nope'; known suites: bimanual_demo, capability, composition, cross_embodiment, cross_env, cross_task, fine_grained, multi_arm, scenarios, smoke, workspace_shift"):
        suite_cells("nope")
    assert set(SUITES) >= {"cross_task", "smoke"}


@pytest.mark.parametrize("args,message", [
    (["--suite", "nope"], "unknown suite 'nope'; known suites:"),
    (["--policy", "telepathy"], "unknown policy 'telepathy'"),
    (["--policy", "scripted:MV_UP,JUMP"], "unknown action 'JUMP'"),
    (["--policy", "scripted:MV_UP@huge"], "policy 'scripted:MV_UP@huge'"),
    (["--policy", "scripted:"], "name the units"),
    (["--policy", "oracle:coarse"], "the oracle takes fine (every move at the fine step) and recover"),
    (["--trials", "0"], "--trials must be at least 1"),
    (["--scenario", "nope.yaml"], "scenario: file not found"),
    (["--policy", "vlm:ollama", "--plugins=+telekinesis"], "telekinesis"),
    (["--policy", "vlm:ollama", "--demo-video", "missing.mp4"], "cannot read a video from missing.mp4"),
])
def test_cli_bad_input_is_one_error_line(args, message, tmp_path, capsys):
    assert main(["eval", "--out", str(tmp_path / "x"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0]
    assert not (tmp_path / "x").exists()


def test_oracle_fine_names_the_fine_step_oracle():
    from showharness_drake.policy_registry import OracleOptions
    assert parse_policy("oracle").options == OracleOptions(fine_only=False)
    assert parse_policy("oracle:fine").options == OracleOptions(fine_only=True)
    assert parse_policy("oracle:fine").slug != parse_policy("oracle").slug


def test_cli_out_that_is_a_file(tmp_path, capsys):
    (tmp_path / "f").write_text("")
    assert main(["eval", "--policy", UP, "--out", str(tmp_path / "f")]) == 2
    assert capsys.readouterr().err.startswith("error: --out")


def test_cli_oracle_succeeds(tmp_path, capsys):
    out = tmp_path / "oracle"
    assert main(["eval", "--suite", "smoke", "--policy", "oracle", "--trials", "1", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    [row] = read_results(out / "results.jsonl")
    assert row["success"] and row["reason"] == "success" and row["steps"] > 0 and row["shortest_steps"] > 0
    assert f"| block_to_plate | 1/1 ({row['steps']:.1f}) |" in (out / "summary.md").read_text()
    assert "trials/min" in captured.out and "1/1 (" in captured.out
    # Off a terminal: one line per finished trial, no carriage-return redraws.
    assert "\r" not in captured.err
    assert "eval 1/1 trials  block_to_plate [default]  oracle  success in " in captured.err
    assert captured.err.endswith("\n")


def test_ctrl_c_keeps_finished_rows_and_resumes(tmp_path):
    out = tmp_path / "run"
    policy = "scripted:" + ",".join(["MV_UP", "MV_DOWN"] * 5)
    cmd = [sys.executable, "-m", "showharness_drake.cli", "eval", "--suite", "smoke", "--policy",
           policy, "--trials", "4", "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    results = out / "results.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if results.exists() and results.read_text().count("\n") >= 1:
            break
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGINT)       # what a terminal's Ctrl-C does
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "interrupted:" in err and "resume with: showharness eval" in err and "Traceback" not in err
    kept = read_results(results)
    assert 1 <= len(kept) < 4
    # Resuming runs exactly the missing trials.
    rows = run_suite(suite_cells("smoke"), [policy], 4, 0, 1, out, progress=False)
    assert rows.ran == 4 - len(kept) and len(read_results(results)) == 4
    assert all(r["steps"] == 11 and r["reason"] == "done" for r in rows)
    for r in rows:
        assert read_metadata(out / r["episode"])["status"] == "finished"
