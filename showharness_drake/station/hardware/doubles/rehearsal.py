"""Rehearsal scenarios: a packaged hardware scenario with its arm drivers
pointed at simulated peers (the Piper double, franky-sim) and its cameras
replaced by folders of generated frames. Everything else (arms, tool frames,
boxes, limits, decision settings) is the hardware file's, so a rehearsal runs
the same `showharness run` a rig would."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from showharness_drake.scenario_layers import TAG, layered_tree, merge

PIPER_SCENARIO, RIG_SCENARIO = "piper_hardware", "agilex_dual_hardware"
FRANKA_SCENARIO = "franka_hardware_franky_sim"
FRAME_COUNT = 3
# A distinct flat colour per camera: nothing in them to see, but every view differs.
_COLOURS = ((60, 120, 200), (200, 120, 60), (80, 180, 90))


def arm_names(scenario_name: str) -> list[str]:
    from showharness_drake.paths import resolve_scenario
    raw, _ = layered_tree(resolve_scenario(scenario_name))
    return [arm["name"] for arm in raw["arms"]]


def write_rehearsal(scenario_name: str, out_dir: Path, drivers: dict[str, dict],
                    why: str) -> Path:
    """`out_dir/<scenario_name>_rehearsal.yaml`: the packaged hardware
    scenario with each named arm's driver laid over by `drivers[arm]` and
    every camera reading PNG frames written under `out_dir/frames/<camera>`.
    Checked by loading it (ConfigError on a bad driver field)."""
    from pydrake.common.yaml import yaml_dump

    from showharness_drake.paths import resolve_scenario
    from showharness_drake.scenario import load_scenario

    source = resolve_scenario(scenario_name)
    raw, _ = layered_tree(source)
    out_dir = out_dir.resolve()
    cameras = {}
    for i, camera in enumerate(raw.get("cameras", [])):
        folder = out_dir / "frames" / camera["name"]
        write_frames(folder, _COLOURS[i % len(_COLOURS)], (camera["width"], camera["height"]))
        cameras[camera["name"]] = {TAG: "!ImageFolderCamera", "folder": str(folder), "loop": True}
    over = {"arms": [{"name": name, "driver": driver} for name, driver in drivers.items()],
            "camera_drivers": cameras}
    merged = merge(raw, over, named_lists=True)
    path = out_dir / f"{scenario_name}_rehearsal.yaml"
    out_dir.mkdir(parents=True, exist_ok=True)
    path.write_text(f"# {source.name} for a rehearsal on this machine: {why}; cameras\n"
                    f"# replay the PNG frames under {out_dir / 'frames'}. Written by\n"
                    "# `showharness double`; everything else is the hardware file's.\n"
                    + yaml_dump(merged))
    load_scenario(path)
    return path


def write_frames(folder: Path, colour, size, count: int = FRAME_COUNT) -> None:
    """`count` PNG frames of `size` (w, h): a flat colour and a bar that
    moves from frame to frame (a camera that replays them visibly plays)."""
    import cv2
    folder.mkdir(parents=True, exist_ok=True)
    width, height = size
    for i in range(count):
        rgb = np.zeros((height, width, 3), np.uint8)
        rgb[:] = colour
        top = (height // 8) * (1 + 2 * i) % max(1, height - height // 8)
        rgb[top:top + height // 8, width // 8:width // 3] = 255
        cv2.imwrite(str(folder / f"{i:04d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
