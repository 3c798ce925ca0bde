"""A simulated peer slower than real time paces the episode
(station/hardware/pacing.py): franky-sim, held to well under half of real
time (SIGSTOP/SIGCONT of its process, as a loaded machine would), still
settles every unit within time budgets counted on its own clock, where a
wall-clock loop would time them out."""

import os
import signal
import threading

import pytest

pytest.importorskip("franky_sim")

from franky_sim_helpers import franky_sim, franky_sim_scenario, write_franky_sim_scenario  # noqa: E402
from showharness_drake import cli  # noqa: E402
from showharness_drake.data.episodes import read_episode  # noqa: E402

RUN, HELD = 0.03, 0.06      # s franky-sim runs, then stands still: at most 1/3 of its pace


class Throttle:
    """Stop and continue a process group in turn, in a thread of its own."""

    def __init__(self, pid: int):
        self._pid, self._stop = pid, threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.wait(RUN):
            os.killpg(self._pid, signal.SIGSTOP)
            self._stop.wait(HELD)
            os.killpg(self._pid, signal.SIGCONT)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5)
        os.killpg(self._pid, signal.SIGCONT)


@pytest.mark.slow
def test_units_on_a_throttled_franky_sim_settle_within_budgets_of_its_own_time(tmp_path):
    out = tmp_path / "episode"
    with franky_sim(tmp_path) as server:
        path = tmp_path / "franky_sim.yaml"
        write_franky_sim_scenario(franky_sim_scenario(server.host, tmp_path / "frames"), path)
        with Throttle(server.process.pid):
            code = cli.main(["run", "--scenario", str(path), "--scenario-text",
                             "{decision: {move_time_budget: 2.5}}", "--policy", "scripted",
                             "--tokens", "MV_UP", "MV_DOWN", "DONE", "--yes", "--out", str(out)])
    episode = read_episode(out)
    rows = episode.steps
    assert code == 0, rows
    assert [r["token"] for r in rows] == ["MV_UP", "MV_DOWN", "DONE"]
    for row in rows[:2]:
        assert not row["timed_out"] and row["status"] == "ok", row
        assert row["settle_time"] < 2.5
    # The throttle held: the episode took far longer on the wall than on the arm's clock.
    result = episode.metadata["result"]
    assert result["wall_time"] > 1.8 * result["sim_time"], result
