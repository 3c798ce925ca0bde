"""The hardware station's camera drivers (station/hardware/cameras.py) on real
sources: PNG files and an mp4 written with OpenCV, read back through OpenCV's
capture and the image folder, and a RealSense recording made with
pyrealsense2's software device and played back through the RealSense driver."""

import time

import cv2
import numpy as np
import pytest
from process_stall import hold_the_gil
from pydrake.systems.sensors import CameraConfig

from showharness_drake.config_errors import ConfigError
from showharness_drake.station.hardware import make_camera_driver
from showharness_drake.station.hardware.cameras import (
    ImageFolder, OpenCvCapture, RealSenseColor, fit_to_camera)
from showharness_drake.station.hardware.config import (
    ImageFolderCamera, OpenCvCamera, RealSenseCamera)
from showharness_drake.station.hardware.drivers import CameraStalled, DriverFault


def camera(width, height, name="agentview"):
    return CameraConfig(name=name, width=width, height=height)


def random_frames(count, height, width, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (height, width, 3), dtype=np.uint8) for _ in range(count)]


def write_png(path, rgb):
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def frames_until_stall(driver, limit_s=5.0, stamps=None):
    """Every distinct frame latest() returned, in order, and the stall that
    ended them; their arrival times go to `stamps` if given."""
    seen, deadline = [], time.monotonic() + limit_s
    while time.monotonic() < deadline:
        try:
            frame, stamp = driver.latest_stamped()
        except CameraStalled as stall:
            return seen, stall
        if not seen or frame is not seen[-1]:
            seen.append(frame)
            if stamps is not None:
                stamps.append(stamp)
        time.sleep(0.005)
    raise AssertionError(f"no CameraStalled within {limit_s} s")


def indices_in(seen, written):
    """Which written frame each seen frame is, exactly (None: no exact match)."""
    return [next((i for i, w in enumerate(written) if np.array_equal(s, w)), None) for s in seen]


@pytest.fixture
def started():
    drivers = []

    def start(driver):
        drivers.append(driver)
        driver.start()
        return driver

    yield start
    for driver in drivers:
        driver.close()
        assert driver._thread is None or not driver._thread.is_alive()


# -- the resize rule ---------------------------------------------------------------------------

def test_fit_crops_the_centre_to_the_aspect_then_area_averages():
    pattern = random_frames(1, 4, 4)[0]
    centre = np.kron(pattern, np.ones((2, 2, 1), np.uint8))    # 8x8 of 2x2 constant blocks
    wide = np.full((8, 16, 3), 255, np.uint8)
    wide[:, 4:12] = centre
    np.testing.assert_array_equal(fit_to_camera(wide, 4, 4), pattern)
    tall = np.zeros((16, 8, 3), np.uint8)
    tall[4:12] = centre
    np.testing.assert_array_equal(fit_to_camera(tall, 4, 4), pattern)
    # Same size: the very pixels; enlarging a flat image keeps it flat.
    np.testing.assert_array_equal(fit_to_camera(wide, 16, 8), wide)
    grown = fit_to_camera(np.full((3, 4, 3), 77, np.uint8), 8, 6)
    assert grown.shape == (6, 8, 3) and (grown == 77).all()


# -- OpenCV: image sequences and video files ---------------------------------------------------

def test_png_sequence_through_opencv_gives_the_exact_pixels_in_order(tmp_path, started):
    written = random_frames(6, 6, 8)
    for i, rgb in enumerate(written):
        write_png(tmp_path / f"{i:04d}.png", rgb)
    driver = started(OpenCvCapture(camera(8, 6), OpenCvCamera(file=str(tmp_path / "%04d.png"),
                                                                timeout=0.4)))
    seen, stall = frames_until_stall(driver)
    order = indices_in(seen, written)
    assert None not in order, "a frame differs from every written PNG"
    assert order == sorted(order) and len(order) >= 2 and order[-1] == 5
    assert all(f.shape == (6, 8, 3) and f.dtype == np.uint8 for f in seen)
    assert "ended after 6 frames" in str(stall)
    assert driver.versions()["opencv_backend"]


def test_an_mp4_written_by_opencv_plays_at_its_rate(tmp_path, started):
    path, levels = tmp_path / "clip.mp4", [20, 60, 100, 140, 180, 220]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 20, (32, 24))
    assert writer.isOpened(), "this OpenCV cannot write mp4v"
    for level in levels:
        writer.write(np.full((24, 32, 3), level, np.uint8))
    writer.release()
    driver = started(OpenCvCapture(camera(16, 12), OpenCvCamera(file=str(path), timeout=0.4)))
    t0 = time.monotonic()
    seen, stall = frames_until_stall(driver)
    played = time.monotonic() - t0 - 0.4
    means = [float(f.mean()) for f in seen]
    assert all(f.shape == (12, 16, 3) for f in seen)
    assert len(means) >= 3 and means == sorted(means)
    assert means[-1] == pytest.approx(220, abs=6)      # lossy codec: close, not exact
    # Six frames at 20 fps take 0.3 s: paced, not decoded in a burst.
    assert played >= 0.15
    assert "ended after 6 frames" in str(stall)


# -- the image folder ------------------------------------------------------------------------

def test_image_folder_plays_its_files_in_name_order_with_exact_pixels(tmp_path, started):
    written = random_frames(4, 6, 8, seed=1)
    names = ["frame_10.png", "frame_2.png", "frame_30.png", "frame_4.png"]  # name order, not number
    for name, rgb in reversed(list(zip(names, written))):
        write_png(tmp_path / name, rgb)
    (tmp_path / "notes.txt").write_text("not an image")
    driver = started(ImageFolder(camera(8, 6), ImageFolderCamera(
        folder=str(tmp_path), pattern="frame_*.png", fps=5, timeout=0.5)))
    stamps = []
    seen, stall = frames_until_stall(driver, stamps=stamps)
    assert indices_in(seen, written) == [0, 1, 2, 3]
    assert "the 4 images" in str(stall) and "loop: false" in str(stall)
    # One per 1/fps = 0.2 s (the schedule may catch up by at most one period).
    assert stamps == sorted(stamps) and stamps[-1] - stamps[0] >= 0.35


def test_image_folder_frames_are_cropped_and_resized_to_the_camera(tmp_path, started):
    pattern = random_frames(1, 3, 4, seed=2)[0]
    wide = np.zeros((6, 12, 3), np.uint8)           # 2:1; the camera is 4:3
    wide[:, 2:10] = np.kron(pattern, np.ones((2, 2, 1), np.uint8))
    write_png(tmp_path / "a.png", wide)
    driver = started(ImageFolder(camera(4, 3), ImageFolderCamera(
        folder=str(tmp_path), fps=20, loop=True, timeout=0.5)))
    np.testing.assert_array_equal(driver.latest(), pattern)


def test_a_looping_folder_keeps_delivering_past_the_timeout(tmp_path, started):
    written = random_frames(2, 4, 4, seed=3)
    for i, rgb in enumerate(written):
        write_png(tmp_path / f"{i}.png", rgb)
    driver = started(ImageFolder(camera(4, 4), ImageFolderCamera(
        folder=str(tmp_path), fps=20, loop=True, timeout=0.3)))
    seen, end = [], time.monotonic() + 1.0
    while time.monotonic() < end:
        seen.append(indices_in([driver.latest()], written)[0])
        time.sleep(0.01)
    assert set(seen) == {0, 1}
    assert seen.index(1) < len(seen) - 1 - seen[::-1].index(0)     # back to 0 after 1


def test_a_stalled_process_is_not_taken_for_a_stalled_camera(tmp_path, started):
    """This process could not run for longer than the timeout while the camera
    went on capturing: latest() gives the capture thread its chance first."""
    written = random_frames(2, 4, 4, seed=5)
    for i, rgb in enumerate(written):
        write_png(tmp_path / f"{i}.png", rgb)
    driver = started(ImageFolder(camera(4, 4), ImageFolderCamera(
        folder=str(tmp_path), fps=20, loop=True, timeout=1.0)))
    for _ in range(2):
        hold_the_gil(1.5)
        frame, stamp = driver.latest_stamped()
        assert indices_in([frame], written)[0] in (0, 1)
        assert time.monotonic() - stamp < 1.0          # a frame that came after the stall


# -- a frozen camera ---------------------------------------------------------------------------

def test_a_frozen_camera_stalls_after_its_timeout_not_a_frozen_frame(tmp_path, started):
    for i, rgb in enumerate(random_frames(2, 4, 4, seed=4)):
        write_png(tmp_path / f"{i}.png", rgb)
    driver = started(ImageFolder(camera(4, 4, name="wrist"), ImageFolderCamera(
        folder=str(tmp_path), fps=20, timeout=0.3)))
    with pytest.raises(CameraStalled) as stall:
        for _ in range(1000):
            driver.latest()
            time.sleep(0.005)
    message = str(stall.value)
    assert message.startswith("camera wrist: no new frame for ") and "(timeout 0.3 s)" in message
    age = float(message.split("no new frame for ")[1].split(" s")[0])
    assert 0.3 <= age < 3
    with pytest.raises(CameraStalled):
        driver.latest()                  # and it stays stalled


def test_an_unreadable_image_is_a_driver_fault(tmp_path, started):
    write_png(tmp_path / "a.png", random_frames(1, 4, 4)[0])
    (tmp_path / "b.png").write_bytes(b"not a png")
    driver = started(ImageFolder(camera(4, 4), ImageFolderCamera(
        folder=str(tmp_path), fps=20, timeout=0.5)))
    with pytest.raises(DriverFault, match=r"cannot read image .*b\.png"):
        for _ in range(200):
            driver.latest()
            time.sleep(0.01)


def test_a_timeout_shorter_than_the_frame_period_is_refused():
    with pytest.raises(ConfigError, match="camera.timeout"):
        ImageFolderCamera(folder=".", fps=2, timeout=0.4).validate()
    with pytest.raises(ConfigError, match="camera.timeout"):
        RealSenseCamera(serial="1", fps=30, timeout=0.02).validate()
    RealSenseCamera(playback="take.db3", fps=30, timeout=0.02).validate()   # its own rate


# -- missing sources ---------------------------------------------------------------------------

@pytest.mark.parametrize("make, words", [
    (lambda d: OpenCvCapture(camera(4, 4), OpenCvCamera(file=str(d / "gone.mp4"))), "not found"),
    (lambda d: OpenCvCapture(camera(4, 4), OpenCvCamera(file=str(d / "no" / "%04d.png"))),
     "not found"),
    (lambda d: OpenCvCapture(camera(4, 4), OpenCvCamera(file=str(d / "text.mp4"))),
     "cannot open"),
    (lambda d: OpenCvCapture(camera(4, 4), OpenCvCamera(device=63)), "cannot open video device 63"),
    (lambda d: ImageFolder(camera(4, 4), ImageFolderCamera(folder=str(d / "no"))), "not found"),
    (lambda d: ImageFolder(camera(4, 4), ImageFolderCamera(folder=str(d), pattern="*.jpg")),
     "no files match"),
    (lambda d: RealSenseColor(camera(4, 4), RealSenseCamera(playback=str(d / "gone.db3"))),
     "recording .* not found"),
])
def test_a_missing_source_is_a_driver_fault_at_start(tmp_path, make, words):
    (tmp_path / "text.mp4").write_text("not a video")
    driver = make(tmp_path)
    with pytest.raises(DriverFault, match=words) as fault:
        driver.start()
    assert str(fault.value).startswith("camera agentview: ")
    driver.close()


# -- RealSense: a software device's recording, played back ------------------------------------

def record_software_device(path, frames, fps=30, serial="SW0042"):
    """Record `frames` (RGB) as a RealSense colour stream into `path` (.db3)."""
    rs = pytest.importorskip("pyrealsense2", reason="the hardware extra is not installed")
    height, width = frames[0].shape[:2]
    try:
        device = rs.software_device()
        device.register_info(rs.camera_info.serial_number, serial)
        sensor = device.add_sensor("Color")
        stream = rs.video_stream()
        stream.type, stream.index, stream.uid = rs.stream.color, 0, 1
        stream.width, stream.height, stream.fps, stream.bpp = width, height, fps, 3
        stream.fmt = rs.format.rgb8
        intrinsics = rs.intrinsics()
        intrinsics.width, intrinsics.height = width, height
        intrinsics.ppx, intrinsics.ppy, intrinsics.fx, intrinsics.fy = width / 2, height / 2, 50, 50
        intrinsics.model = rs.distortion.none
        stream.intrinsics = intrinsics
        profile = sensor.add_video_stream(stream).as_video_stream_profile()
        recorder = rs.recorder(str(path), device)
        sensor.open(profile)
        sensor.start(rs.frame_queue(len(frames) + 1))
        for i, rgb in enumerate(frames):
            frame = rs.software_video_frame()
            frame.pixels, frame.stride, frame.bpp = rgb, width * 3, 3
            frame.timestamp, frame.frame_number = i * 1000.0 / fps, i
            frame.domain = rs.timestamp_domain.hardware_clock
            frame.profile = profile
            sensor.on_video_frame(frame)
        sensor.stop()
        sensor.close()
        del recorder                     # closes the file
    except RuntimeError as e:
        pytest.skip(f"pyrealsense2's software device cannot record here: {e}")
    return serial


def test_a_realsense_recording_plays_back_frame_by_frame(tmp_path, started):
    written = random_frames(8, 12, 16, seed=5)
    serial = record_software_device(tmp_path / "rig.db3", written)
    config = RealSenseCamera(playback=str(tmp_path / "rig.db3"), timeout=0.4)
    driver = started(make_camera_driver(camera(16, 12), config))
    assert isinstance(driver, RealSenseColor)
    seen, stall = frames_until_stall(driver)
    order = indices_in(seen, written)
    assert None not in order and order == sorted(order)
    assert len(order) >= 4 and order[-1] == 7          # 8 frames at 30 fps: paced, in order
    assert "ended after 8 frames" in str(stall)
    versions = driver.versions()
    assert versions["pyrealsense2"].startswith("2.") and versions["realsense_serial"] == serial


def test_a_realsense_recording_is_resized_like_any_camera(tmp_path, started):
    pattern = random_frames(1, 6, 8, seed=6)[0]
    record_software_device(tmp_path / "rig.db3", [np.kron(pattern, np.ones((2, 2, 1), np.uint8))])
    driver = started(RealSenseColor(camera(8, 6), RealSenseCamera(
        playback=str(tmp_path / "rig.db3"), timeout=0.4)))
    np.testing.assert_array_equal(driver.latest(), pattern)


def test_a_realsense_serial_that_is_not_connected_is_a_driver_fault():
    pytest.importorskip("pyrealsense2", reason="the hardware extra is not installed")
    driver = RealSenseColor(camera(4, 4), RealSenseCamera(serial="000000000000"))
    with pytest.raises(DriverFault, match="serial '000000000000'.*connected serials"):
        driver.start()
    driver.close()
