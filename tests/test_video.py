"""The one video encoder (showharness_drake/video.py): the episode's
video.mp4 is H.264 that plays from its first frame, odd sizes are padded,
the size limit is the one libx264 really has, and a write that fails while
the episode runs ends the record whole. Read back with PyAV."""

import json
import resource
import signal
import subprocess
import sys

import av
import cv2
import numpy as np
import pytest
from config_helpers import load_scenario_text

from showharness_drake.agent.policies import ScriptedPolicy
from showharness_drake.video import MAX_SIDE, VideoEncoder, size_problem
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.episode import run_episode
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial


def _decoded(path):
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        codec = (stream.codec_context.name, stream.codec_context.pix_fmt, stream.width, stream.height)
        return codec, [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]


def test_the_episode_video_is_h264_and_plays_from_its_first_frame(scenario, tmp_path):
    out = tmp_path / "ep"
    run_episode(prepare_trial(scenario, get_task("block_to_plate")),
                ScriptedPolicy(["MV_UP", "MV_FWD", "MV_DOWN"]), out)
    rows = read_episode(out).steps
    assert read_metadata(out)["video"] == "video.mp4"
    (codec, pix_fmt, width, height), frames = _decoded(out / "video.mp4")
    assert (codec, pix_fmt, width, height) == ("h264", "yuv420p", 512, 256)
    assert len(frames) == len(rows) + 1                     # one per decision, and the final frame
    with av.open(str(out / "video.mp4")) as container:      # the first packet is a keyframe at 0
        first = next(container.demux(video=0))
        assert first.is_keyframe and first.pts == 0
    # The first frame is the two views of step 0 side by side (the caption strip aside).
    png = [cv2.cvtColor(cv2.imread(str(out / f"frames/{v}/0000.png")), cv2.COLOR_BGR2RGB)
           for v in ("agentview", "wrist")]
    expected = np.hstack(png)
    difference = np.abs(frames[0].astype(int) - expected)[:200].mean()
    assert difference < 3.0, difference


@pytest.mark.parametrize("width,height", [(257, 99), (256, 99), (257, 100), (2, 2), (1, 1)])
def test_odd_sizes_are_padded_with_their_edge(tmp_path, width, height):
    # A grey ramp: yuv420p keeps brightness at full resolution (colour at half).
    ramp = np.add.outer(np.linspace(30, 120, height), np.linspace(0, 100, width))
    image = np.dstack([ramp] * 3).astype(np.uint8)
    encoder = VideoEncoder(tmp_path / "v.mp4", width, height, 4.0)
    for _ in range(3):
        encoder.add(image)
    encoder.close()
    (codec, pix_fmt, w, h), frames = _decoded(tmp_path / "v.mp4")
    assert (codec, pix_fmt) == ("h264", "yuv420p") and len(frames) == 3
    assert (w, h) == (width + width % 2, height + height % 2)
    assert np.abs(frames[0][:height, :width].astype(int) - image).mean() < 4.0


@pytest.mark.parametrize("width,accepted", [(MAX_SIDE - 1, True), (MAX_SIDE, True),
                                            (MAX_SIDE + 1, False), (MAX_SIDE + 2, False)])
def test_the_size_limit_is_the_one_libx264_has(tmp_path, width, accepted):
    """size_problem says what the encoder does: libx264 opens a side of
    16384 pixels (an odd 16383 padded to it) and refuses one more."""
    assert (size_problem(width, 16) is None) == accepted
    assert (size_problem(16, width) is None) == accepted
    if accepted:
        encoder = VideoEncoder(tmp_path / "v.mp4", width, 16, 4.0)
        encoder.add(np.zeros((16, width, 3), np.uint8))
        encoder.close()
        assert _decoded(tmp_path / "v.mp4")[0][2:] == (width + width % 2, 16)
    else:
        with pytest.raises(OSError):
            VideoEncoder(tmp_path / "v.mp4", width, 16, 4.0)


def test_views_side_by_side_past_the_old_mp4v_limit_are_accepted():
    """Two 4096 x 4096 views make an 8192 px wide frame, which H.264 takes."""
    text = DEFAULT_SCENARIO.read_text().replace("  width: 256\n  height: 256",
                                                "  width: 4096\n  height: 4096")
    assert [c.width for c in load_scenario_text(text).cameras] == [4096, 4096]


def _limit_file_size(limit: int):
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of death
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
    return apply


def test_a_video_write_that_fails_during_the_episode_stops_it_whole(tmp_path):
    """Noise frames make the video the first file past a real RLIMIT_FSIZE:
    the failure is raised at the frame it happens in (not at close), the
    episode closes with `video: null`, and every row and frame is whole."""
    out = tmp_path / "ep"
    code = (
        "import numpy as np\n"
        "from showharness_drake.records import StepRecord\n"
        "from showharness_drake.durable import RecordingError\n"
        "from showharness_drake.data.recorder import EpisodeRecorder\n"
        f"recorder = EpisodeRecorder({str(out)!r}, {{'task': 't'}}, views=['a', 'b'])\n"
        "rng = np.random.default_rng(0)\n"
        "try:\n"
        "    for step in range(60):\n"
        "        frames = {v: rng.integers(0, 255, (64, 64, 3), np.uint8) for v in 'ab'}\n"
        "        record = StepRecord(step, 'MV_UP', 'move', 0.02, 'policy', 0.0, (0,) * 6, 0.08, 0.0)\n"
        "        recorder.on_decision(record, frames)\n"
        "        recorder.on_step_end(record)\n"
        "except RecordingError as e:\n"
        "    print(step, e)\n"
        "try:\n"
        "    recorder.close({'success': False})\n"
        "except RecordingError as e:\n"
        "    print('close:', e)\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            preexec_fn=_limit_file_size(60_000), timeout=120)
    assert result.returncode == 0 and result.stderr == "", result
    failed, close = result.stdout.splitlines()
    step, message = failed.split(" ", 1)
    assert "video.mp4" in message and "File too large" in message and 0 < int(step) < 60
    assert "video.mp4" in close
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["status"] == "write_error" and meta["video"] is None
    assert meta["recording_errors"] == [message]
    rows = (out / "steps.jsonl").read_text()
    assert rows.endswith("\n") and meta["steps_recorded"] == len(rows.splitlines()) == int(step)
    for row in rows.splitlines():
        for frame in json.loads(row)["frames"].values():
            assert cv2.imread(str(out / frame)) is not None, frame


# A real SIGINT, raised by a line tracer at one line of the video path: the
# stop signal lands exactly there. Each case is a fresh recorder; step k's
# views are one grey level, so the decoded video shows every frame once, in order.
_SIGNAL_AT_EVERY_LINE = """
import inspect, json, signal, sys
import numpy as np
from showharness_drake import interrupts
from showharness_drake.records import EpisodeOutcome, StepRecord
from showharness_drake import video
from showharness_drake.data import recorder as rec

def tracer_for(filename, line, nth):
    seen = [0]
    def local(frame, event, arg):
        if event == "line" and frame.f_lineno == line:
            seen[0] += 1
            if seen[0] == nth:
                sys.settrace(None)
                signal.raise_signal(signal.SIGINT)
        return local
    return lambda frame, event, arg: local if frame.f_code.co_filename == filename else None

targets = []
for function in (video.VideoEncoder.__init__, video.VideoEncoder.add,
                 rec.EpisodeRecorder._add_video_frame, rec.EpisodeRecorder._flush_video_frame):
    lines, start = inspect.getsourcelines(function)
    targets += [(function.__code__.co_filename, start + i) for i in range(1, len(lines))]
for index, (filename, line) in enumerate(targets):
    for nth in (1, 3):
        out = f"{sys.argv[1]}/{index}-{nth}"
        with interrupts.stop_signals_interrupt():
            recorder = rec.EpisodeRecorder(out, {"task": "t"}, views=["a", "b"])
            try:
                sys.settrace(tracer_for(filename, line, nth))
                for step in range(6):
                    frames = {v: np.full((64, 64, 3), 20 + 25 * step, np.uint8) for v in "ab"}
                    record = StepRecord(step, "MV_UP", "move", 0.02, "policy", 0.0, (0,) * 6, 0.08, 0.0)
                    recorder.on_decision(record, frames)
                    recorder.on_step_end(record)
                frames = {v: np.full((64, 64, 3), 20 + 25 * 6, np.uint8) for v in "ab"}
                recorder.on_episode_end(EpisodeOutcome("done", False, 6, 1.0), frames)
                recorder.close({"success": False})
            except KeyboardInterrupt:
                recorder.close({"detail": "interrupted"}, status="interrupted")
            finally:
                sys.settrace(None)
        print(json.dumps([out, f"{filename}:{line}", nth]))
"""


def test_a_stop_signal_at_any_line_of_the_video_path_leaves_it_whole(tmp_path):
    result = subprocess.run([sys.executable, "-c", _SIGNAL_AT_EVERY_LINE, str(tmp_path)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr[-2000:]
    cases = [json.loads(line) for line in result.stdout.splitlines()]
    assert len(cases) > 40
    for out, where, nth in cases:
        meta = json.loads(open(f"{out}/metadata.json").read())
        rows = len(open(f"{out}/steps.jsonl").read().splitlines())
        assert meta["status"] in ("interrupted", "finished") and "recording_errors" not in meta, \
            (where, nth, meta)
        if rows == 0 and meta["video"] is None:
            continue                                  # stopped before the first frame was due
        assert meta["video"] == "video.mp4", (where, nth, meta)
        levels = [round((frame[:40].mean() - 20) / 25) for frame in _decoded(f"{out}/video.mp4")[1]]
        assert levels == list(range(len(levels))), (where, nth, levels)   # each frame once, in order
        assert len(levels) in (rows, rows + 1), (where, nth, rows, levels)
        assert meta["status"] == "interrupted" or len(levels) == 7, (where, nth, levels)
