"""The VLA-style baseline, end to end on this machine: train a small LeRobot
policy (ACT) from scratch on CPU on continuous-action demonstrations of
block_to_plate, then run it closed loop in Drake (`--policy lerobot:PATH`)
over held-out seeds next to the random policy, and print success, steps and
ms per step. Not part of the suite; docs/baselines/lerobot_act.md has the figures.

    PYTHONPATH=$PWD OMP_NUM_THREADS=2 python bench/bench_lerobot_policy.py \\
        --lerobot-python /work/lerobot-venv/bin/python --work runs/bench_lerobot

Each stage is skipped when its output is already there (rerun to resume):
    WORK/demos     dataset collect --policy oracle:fine --record-rate 10 (the dense record)
    WORK/dataset   dataset export --format lerobot --action ee_pose (10 Hz)
    WORK/act       lerobot-train --policy.type=act, CPU, no pretrained weights
Then the closed loop, each episode recorded under WORK/loop: both policies
under stop_on_success (the LeRobot policy never says DONE), the lerobot one
for up to --control-steps steps at 10 Hz; besides success, whether the block
moved and where the fingers first closed, to tell a miss from a drop.
Demonstrations and closed loop render both views at --view-size pixels (96 by
default: on two 256x256 views one CPU training step took 1.8 s, against 0.4 s).
The tiny ft model's figures on the same seeds are docs/finetune.md's bench.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ACT = ["--policy.type=act", "--policy.device=cpu", "--policy.push_to_hub=false",
       "--policy.pretrained_backbone_weights=null", "--policy.use_amp=false",
       "--policy.chunk_size=20", "--policy.n_action_steps=10", "--policy.dim_model=256",
       "--policy.dim_feedforward=1024", "--policy.n_encoder_layers=2",
       "--policy.n_vae_encoder_layers=2", "--policy.optimizer_lr=1e-4",
       "--policy.optimizer_lr_backbone=1e-4"]


def showharness(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "showharness_drake.cli", *args], check=True)


def train(python: str, dataset: Path, out: Path, steps: int, batch: int) -> float:
    env = dict(os.environ, HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1", WANDB_MODE="disabled")
    start = time.perf_counter()
    subprocess.run([python, "-m", "lerobot.scripts.lerobot_train",
                    "--dataset.repo_id=showharness/block_to_plate", f"--dataset.root={dataset}",
                    "--dataset.video_backend=pyav", *ACT, f"--batch_size={batch}",
                    f"--steps={steps}", f"--save_freq={steps}", "--log_freq=10", "--env_eval_freq=0",
                    "--num_workers=0", "--wandb.enable=false", f"--output_dir={out}"],
                   check=True, env=env)
    return time.perf_counter() - start


def view_override(side: int) -> str:
    """--scenario-text that renders both franka_sim views at side x side."""
    views = ", ".join(f"{{name: {name}, width: {side}, height: {side}}}"
                      for name in ("agentview", "wrist"))
    return f"cameras: [{views}]"


def first_close_miss(folder: Path, block_xy) -> float | None:
    """cm (in the table plane) from the block's start to the tool where the
    fingers first close past 6 cm (open 8 cm, the block 4 cm), or None."""
    from showharness_drake.data.episodes import read_episode
    for row in read_episode(folder).steps:
        if row["gripper_width"] < 0.06:
            return 100 * float(np.linalg.norm(np.subtract(row["ee_pose"][:2], block_xy)))
    return None


def closed_loop(policy_text: str, seeds: list[int], python: str, control_steps: int,
                view_side: int, out: Path) -> list[dict]:
    from showharness_drake.agent.lerobot.settings import PYTHON_ENV, lerobot_arg
    from showharness_drake.episode import run_episode
    from showharness_drake.policy_registry import make_policy
    from showharness_drake.protocol import EpisodeProtocol
    from showharness_drake.scenario import load_scenario
    from showharness_drake.tasks import get_task
    from showharness_drake.tasks.trial import prepare_trial
    os.environ[PYTHON_ENV] = python
    scenario = load_scenario("franka_sim", view_override(view_side))
    task = get_task("block_to_plate")
    rows = []
    for seed in seeds:
        trial = prepare_trial(scenario, task, seed=seed)
        name, _, arg = policy_text.partition(":")
        options = lerobot_arg(f"{arg},max_steps={control_steps}") if name == "lerobot" else None
        policy = make_policy(name, trial, options)
        folder = out / f"{name}_seed{seed}"
        if folder.exists():     # a rerun records afresh
            shutil.rmtree(folder)
        result = run_episode(trial, policy, folder, protocol=EpisodeProtocol.STOP_ON_SUCCESS)
        stats = result.policy_stats or {}
        # How far the block ended from where it started (did the policy ever carry
        # it?), and how far from it the fingers first closed (a miss, or a drop?).
        final = (result.final_state or {}).get("bodies", {}).get("block::block", {})
        start = trial.placement["block::block"].translation()
        moved = (100 * float(np.linalg.norm(np.subtract(final["xyz"], start)))
                 if "xyz" in final else None)
        miss = first_close_miss(folder, start[:2])
        rows.append({"policy": name, "seed": seed, "success": result.success,
                     "reason": result.reason, "steps": result.steps,
                     "sim_s": round(result.sim_time, 1), "wall_s": round(result.wall_time, 1),
                     "ms_per_step": round(1000 * result.timing["loop"] / max(result.steps, 1), 1),
                     "ms_per_call": stats.get("ms_per_call"),
                     "block_moved_cm": None if moved is None else round(moved, 1),
                     "first_close_miss_cm": miss if miss is None else round(miss, 1)})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--lerobot-python", required=True)
    parser.add_argument("--work", default="runs/bench_lerobot")
    parser.add_argument("--episodes", type=int, default=24, help="demonstrations collected")
    parser.add_argument("--train-steps", type=int, default=600)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--held-out", type=int, default=10, help="evaluation seeds, from 1000")
    parser.add_argument("--control-steps", type=int, default=300, help="30 s at 10 Hz")
    parser.add_argument("--view-size", type=int, default=96, help="pixels a side, both views")
    args = parser.parse_args()
    work = Path(args.work)
    demos, dataset, act = work / "demos", work / "dataset", work / "act"
    if not dataset.exists() and not demos.exists():
        showharness("dataset", "collect", "--task", "block_to_plate", "--policy", "oracle:fine",
                    "--episodes", str(args.episodes), "--record-rate", "10",
                    "--scenario-text", f"{{decision: {{max_steps: 120}}, {view_override(args.view_size)}}}",
                    "--out", str(demos))
    if not dataset.exists():
        showharness("dataset", "export", str(demos / "episodes"), "--format", "lerobot",
                    "--action", "ee_pose", "--out", str(dataset))
    checkpoint = act / "checkpoints" / "last" / "pretrained_model"
    train_s = None
    if not checkpoint.exists():
        train_s = train(args.lerobot_python, dataset.resolve(), act, args.train_steps, args.batch)
    seeds = list(range(1000, 1000 + args.held_out))
    loop = dict(python=args.lerobot_python, control_steps=args.control_steps,
                view_side=args.view_size, out=work / "loop")
    rows = (closed_loop(f"lerobot:{checkpoint}", seeds, **loop)
            + closed_loop("random", seeds, **loop))
    info = json.loads((dataset / "meta" / "info.json").read_text())
    trained = json.loads((checkpoint / "train_config.json").read_text())
    print(f"\ndemonstrations: {info['total_episodes']} oracle:fine episodes, "
          f"{info['total_frames']} frames at 10 Hz; "
          f"ACT trained {trained['steps']} steps x batch {trained['batch_size']} on CPU"
          + (f" in {train_s / 60:.1f} min" if train_s else ""))
    print("| policy | success | block moved > 2 cm | first close, cm from the block | "
          "mean steps | ms per step (loop) | ms per policy call |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name in ("lerobot", "random"):
        mine = [r for r in rows if r["policy"] == name]
        calls = [r["ms_per_call"] for r in mine if r["ms_per_call"] is not None]
        mean = lambda key: sum(r[key] for r in mine) / len(mine)
        call = f"{sum(calls) / len(calls):.0f}" if calls else "-"
        carried = sum((r["block_moved_cm"] or 0) > 2 for r in mine)
        misses = sorted(r["first_close_miss_cm"] for r in mine if r["first_close_miss_cm"] is not None)
        miss = (f"median {misses[len(misses) // 2]:.1f} ({len(misses)} closed)" if misses
                else "never closed")
        print(f"| {name} | {sum(r['success'] for r in mine)}/{len(mine)} | {carried}/{len(mine)} | "
              f"{miss} | {mean('steps'):.0f} | "
              f"{mean('ms_per_step'):.0f} | {call} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
