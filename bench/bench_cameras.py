#!/usr/bin/env python3
"""What the hardware station's cameras cost: the crop-and-resize of one
frame (fit_to_camera) from common device sizes to a 256x256 view, and, for
an image folder and a RealSense recording played through their drivers at
30 fps, the frame rate delivered, the time a latest() call takes and the age
of the frame it returns while a reader polls at 100 Hz. Prints a table;
asserts nothing.

    .venv/bin/python bench/bench_cameras.py [--seconds 3]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from pydrake.systems.sensors import CameraConfig

from showharness_drake.station.hardware.cameras import ImageFolder, RealSenseColor, fit_to_camera
from showharness_drake.station.hardware.config import ImageFolderCamera, RealSenseCamera

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_hardware_cameras import record_software_device  # noqa: E402  the tests' recorder

VIEW = CameraConfig(name="agentview", width=256, height=256)


def picture(width, height, seed):
    """A smooth image with some noise: compresses like a camera frame, not like noise."""
    y, x = np.mgrid[0:height, 0:width]
    base = np.stack([x * 255 // width, y * 255 // height, (x + y) * 127 // (width + height)], -1)
    noise = np.random.default_rng(seed).integers(0, 12, (height, width, 3))
    return (base + noise).clip(0, 255).astype(np.uint8)


def percentiles(values, scale):
    p50, p99 = np.percentile(np.asarray(values) * scale, [50, 99])
    return f"{p50:8.2f} {p99:8.2f}"


def bench_fit():
    print("fit_to_camera to 256x256 (ms per frame, median of 200)")
    for width, height in [(640, 480), (1280, 720), (1920, 1080)]:
        frame = picture(width, height, 0)
        times = []
        for _ in range(200):
            start = time.perf_counter()
            fit_to_camera(frame, 256, 256)
            times.append(time.perf_counter() - start)
        print(f"  {width}x{height}: {np.median(times) * 1e3:.2f}")


def bench_driver(label, driver, seconds):
    driver.start()
    try:
        calls, ages, frames, last = [], [], 0, None
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            start = time.perf_counter()
            frame, stamp = driver.latest_stamped()
            calls.append(time.perf_counter() - start)
            if frame is not last:
                frames, last = frames + 1, frame
            ages.append(time.monotonic() - stamp)
            time.sleep(0.01)
    finally:
        driver.close()
    print(f"  {label:34s} {frames / seconds:6.1f} {percentiles(calls, 1e6)} "
          f"{percentiles(ages, 1e3)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    bench_fit()
    print(f"\ndrivers at 30 fps, read at 100 Hz for {args.seconds:g} s")
    print(f"  {'source':34s} {'fps':>6s} {'call p50':>8s} {'p99 us':>8s} {'age p50':>8s} "
          f"{'p99 ms':>8s}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "frames"
        folder.mkdir()
        for i in range(30):
            cv2.imwrite(str(folder / f"{i:03d}.png"), picture(640, 480, i))
        bench_driver("image folder, 640x480 PNG, loop", ImageFolder(VIEW, ImageFolderCamera(
            folder=str(folder), fps=30, loop=True, timeout=1.0)), args.seconds)
        frames = [cv2.cvtColor(picture(640, 480, i), cv2.COLOR_BGR2RGB)
                  for i in range(int(30 * args.seconds) + 30)]
        record_software_device(Path(tmp) / "rig.db3", frames)
        bench_driver("RealSense recording, 640x480 RGB8", RealSenseColor(VIEW, RealSenseCamera(
            playback=str(Path(tmp) / "rig.db3"), timeout=1.0)), args.seconds)


if __name__ == "__main__":
    main()
