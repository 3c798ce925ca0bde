"""Load a LeRobot export of episode folders in the real `lerobot`
LeRobotDataset, offline, and compare frames, actions, states and tasks with
the episode folders it came from. Prints what it checked and exits 1 on a
mismatch.

lerobot needs Python >= 3.12 and a large install (torch), so it lives in a
virtual environment of its own; the export code needs no Drake, so the
project is put on the path rather than installed there:

    python3.12 -m venv /tmp/lerobot-venv
    /tmp/lerobot-venv/bin/pip install "lerobot[dataset]"
    PYTHONPATH=. /tmp/lerobot-venv/bin/python bench/check_lerobot_export.py data/sim_block [--export DIR]

Without --export it exports `episodes` into a temporary folder first.
`--action ee_pose|ee_delta|joint` checks the continuous-action export
(episodes recorded with --record-rate) against the dense records: every
frame's action, state, timestamp and simulated time, and sampled images.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("HF_HUB_OFFLINE", "1")       # never reach for the hub


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("episodes", help="the folder of episode folders that was exported")
    parser.add_argument("--export", help="an existing LeRobot export of it (default: export now)")
    parser.add_argument("--samples", type=int, default=40, help="frames compared")
    parser.add_argument("--fps", type=int, default=10)
    parser.add_argument("--action", default="unit", choices=["unit", "ee_pose", "ee_delta", "joint"])
    parser.add_argument("--rate", type=int, default=10, help="--action ee_*|joint: ticks per second")
    parser.add_argument("--video-backend", default="pyav",
                        help="lerobot's decoder: pyav (needs no system FFmpeg) or torchcodec")
    args = parser.parse_args()

    from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

    from showharness_drake.data.export import canonical_token, select_episodes
    from showharness_drake.data.lerobot import export_lerobot

    if args.action != "unit":
        return check_continuous(args, LeRobotDataset, select_episodes(args.episodes))
    episodes = [e for e in select_episodes(args.episodes) if e.steps]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.export) if args.export else Path(tmp) / "export"
        if not args.export:
            start = time.perf_counter()
            export_lerobot(episodes, root, fps=args.fps)
            print(f"exported {len(episodes)} episodes in {time.perf_counter() - start:.1f} s")
        start = time.perf_counter()
        dataset = LeRobotDataset("local/showharness", root=root, video_backend=args.video_backend)
        print(f"LeRobotDataset loaded in {time.perf_counter() - start:.1f} s: "
              f"{dataset.num_episodes} episodes, {dataset.num_frames} frames, fps {dataset.fps}")
        rows = [(e, i, s) for e in episodes for i, s in enumerate(e.steps)]
        failures = []
        if dataset.num_frames != len(rows) or dataset.num_episodes != len(episodes):
            failures.append(f"sizes: {dataset.num_episodes} episodes / {dataset.num_frames} frames, "
                            f"expected {len(episodes)} / {len(rows)}")
        names = dataset.meta.features["action"]["names"]
        picks = np.linspace(0, len(rows) - 1, min(args.samples, len(rows))).round().astype(int)
        worst = 0.0
        start = time.perf_counter()
        for index in picks:
            episode, k, step = rows[index]
            item = dataset[int(index)]
            action = names[int(item["action"].reshape(-1)[0])]
            if action != canonical_token(step["token"]):
                failures.append(f"frame {index}: action {action}, expected {step['token']}")
            if item["task"] != episode.instruction:
                failures.append(f"frame {index}: task {item['task']!r}")
            state = item["observation.state"].numpy()
            expected = [*step["ee_pose"], step["gripper_width"], *step.get("joint_positions", [])]
            if not np.allclose(state, expected, atol=1e-5, equal_nan=True):
                failures.append(f"frame {index}: observation.state differs")
            for view in episode.views:
                image = item[f"observation.images.{view}"].numpy()      # C, H, W in [0, 1]
                png = episode.frame(step, view).astype(np.float32) / 255.0
                difference = float(np.abs(image.transpose(1, 2, 0) - png).mean())
                worst = max(worst, difference)
                if difference > 0.02:
                    failures.append(f"frame {index} {view}: mean difference {difference:.3f}")
        print(f"compared {len(picks)} frames in {time.perf_counter() - start:.1f} s; worst mean "
              f"pixel difference {worst:.4f} (video vs PNG, 0..1)")
    for failure in failures:
        print("MISMATCH", failure)
    print("lerobot export: " + ("OK" if not failures else f"{len(failures)} mismatches"))
    return 1 if failures else 0


def expected_rows(episode, ticks, action: str) -> tuple[np.ndarray, np.ndarray]:
    """(state, action) per tick, computed here from the dense samples: poses
    compared as rotation matrices (the export unwraps the angles)."""
    from showharness_drake.data.lerobot_continuous import rotation_matrix, rotation_vector
    states, actions = [], []
    for now, after in zip(ticks[:-1], ticks[1:]):
        state, target = [], []
        for arm in now.arms:
            a, b = now.arms[arm], after.arms[arm]
            if action == "joint":
                state += [*a.joint_positions, a.gripper_width]
                target += [*b.joint_positions, b.gripper_width]
                continue
            state += [*a.ee_pose, a.gripper_width]
            if action == "ee_pose":
                target += [*b.ee_pose, b.gripper_width]
            else:
                turn = rotation_matrix(b.ee_pose[3:]) @ rotation_matrix(a.ee_pose[3:]).T
                target += [*(np.subtract(b.ee_pose[:3], a.ee_pose[:3])), *rotation_vector(turn),
                           b.gripper_width]
        states.append(state)
        actions.append(target)
    return np.array(states), np.array(actions)


def same(got: np.ndarray, want: np.ndarray, angles: bool) -> bool:
    """Equal to float32 precision; with `angles`, each arm's [3:6] compared as rotations."""
    from showharness_drake.data.lerobot_continuous import rotation_matrix
    if not angles:
        return bool(np.allclose(got, want, atol=2e-5))
    for k in range(0, len(want), 7):
        if not (np.allclose(got[k:k + 3], want[k:k + 3], atol=2e-5)
                and np.allclose(got[k + 6], want[k + 6], atol=2e-5)
                and np.allclose(rotation_matrix(got[k + 3:k + 6]),
                                rotation_matrix(want[k + 3:k + 6]), atol=1e-4)):
            return False
    return True


def check_continuous(args, LeRobotDataset, episodes) -> int:
    from showharness_drake.data.lerobot_continuous import export_lerobot_continuous, pick_ticks

    failures, worst = [], {"state": 0.0, "action": 0.0, "timestamp": 0.0, "sim_time": 0.0,
                           "pixels": 0.0}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.export) if args.export else Path(tmp) / "export"
        if not args.export:
            start = time.perf_counter()
            export_lerobot_continuous(episodes, root, args.action, rate=args.rate)
            print(f"exported {len(episodes)} episodes ({args.action} at {args.rate} Hz) in "
                  f"{time.perf_counter() - start:.1f} s")
        start = time.perf_counter()
        dataset = LeRobotDataset("local/showharness", root=root, video_backend=args.video_backend)
        print(f"LeRobotDataset loaded in {time.perf_counter() - start:.1f} s: "
              f"{dataset.num_episodes} episodes, {dataset.num_frames} frames, fps {dataset.fps}")
        rows = []
        for episode in episodes:
            ticks = pick_ticks(episode.samples, args.rate, str(episode.path))
            states, actions = expected_rows(episode, ticks, args.action)
            rows += [(episode, k, tick, states[k], actions[k]) for k, tick in enumerate(ticks[:-1])]
        if dataset.num_frames != len(rows) or dataset.num_episodes != len(episodes):
            failures.append(f"sizes: {dataset.num_episodes} episodes / {dataset.num_frames} "
                            f"frames, expected {len(episodes)} / {len(rows)}")
        angles = args.action == "ee_pose"
        images = set(np.linspace(0, len(rows) - 1, min(args.samples, len(rows))).round().astype(int))
        start = time.perf_counter()
        for index, (episode, k, tick, state, action) in enumerate(rows):
            item = dataset[index]
            got_state, got_action = item["observation.state"].numpy(), item["action"].numpy()
            if not same(got_state, state, args.action != "joint"):
                failures.append(f"frame {index}: observation.state differs")
            if not same(got_action, action, angles):
                failures.append(f"frame {index}: action differs")
            if not angles:
                worst["action"] = max(worst["action"], float(np.abs(got_action - action).max()))
            worst["timestamp"] = max(worst["timestamp"], abs(float(item["timestamp"]) - k / args.rate))
            worst["sim_time"] = max(worst["sim_time"], abs(float(item["sim_time"]) - tick.time))
            if item["task"] != episode.instruction:
                failures.append(f"frame {index}: task {item['task']!r}")
            if index in images:
                for view in episode.views:
                    image = item[f"observation.images.{view}"].numpy()
                    png = episode.sample_frame(tick, view).astype(np.float32) / 255.0
                    difference = float(np.abs(image.transpose(1, 2, 0) - png).mean())
                    worst["pixels"] = max(worst["pixels"], difference)
                    if difference > 0.02:
                        failures.append(f"frame {index} {view}: mean difference {difference:.3f}")
        if worst["timestamp"] > 1e-4 or worst["sim_time"] > 1e-4:
            failures.append(f"timestamps off by {worst['timestamp']:.2g} s, sim_time by "
                            f"{worst['sim_time']:.2g} s")
        print(f"compared all {len(rows)} frames' state, action, timestamp, sim_time and "
              f"{len(images)} frames' images in {time.perf_counter() - start:.1f} s; worst: "
              + ", ".join(f"{k} {v:.2g}" for k, v in worst.items())
              + " (pixels: mean difference video vs PNG, 0..1)")
    for failure in failures[:20]:
        print("MISMATCH", failure)
    print(f"lerobot {args.action} export: " + ("OK" if not failures else f"{len(failures)} mismatches"))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
