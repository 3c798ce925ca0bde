"""interrupts.held(): a stop signal that arrives inside the block is raised
when it ends, in the main thread, also when another thread held it."""

import os
import signal
import threading
import time

import pytest

from showharness_drake import interrupts


def test_a_signal_inside_held_is_raised_when_the_block_ends():
    with interrupts.stop_signals_interrupt():
        with pytest.raises(interrupts.Interrupted) as stopped:
            with interrupts.held():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)              # the handler ran: deferred, not raised
                reached = True
        assert reached and stopped.value.signum == signal.SIGTERM


def test_a_signal_held_by_another_thread_goes_back_to_the_main_thread():
    finished = []

    def close_devices():
        with interrupts.held():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.1)
        finished.append(True)                 # the worker itself is not interrupted

    with interrupts.stop_signals_interrupt():
        with pytest.raises(interrupts.Interrupted) as stopped:
            worker = threading.Thread(target=close_devices)
            worker.start()
            while worker.is_alive():
                time.sleep(0.01)
            time.sleep(0.1)                   # the re-sent signal reaches the main thread
    worker.join()
    assert finished == [True] and stopped.value.signum == signal.SIGINT


def test_gumi_stops_whole_when_a_second_ctrl_c_comes_while_it_closes():
    """`showharness gumi` stops with signals held: a Ctrl-C during the stop
    (devices closing) waits for it and turns into the exit status."""
    from showharness_drake.commands.gumi import _stop_holding_signals

    class Closing:
        closed = False

        def stop(self):
            threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)).start()
            time.sleep(0.3)                  # the devices take their time
            Closing.closed = True
    with interrupts.stop_signals_interrupt():
        assert _stop_holding_signals(Closing()) == 130
    assert Closing.closed


_HANDLER_MEETS_THE_LOCK = """
import signal
from showharness_drake import interrupts
try:
    with interrupts.stop_signals_interrupt():
        with interrupts.held():
            with interrupts._lock:             # as held() holds it while it counts
                signal.raise_signal(signal.SIGTERM)   # the handler runs right here
            print("deferred", flush=True)
except interrupts.Interrupted as e:
    print("raised", e.signum, flush=True)
"""


def test_a_stop_signal_while_the_main_thread_holds_the_lock_is_deferred_not_a_deadlock():
    import subprocess
    import sys
    done = subprocess.run([sys.executable, "-c", _HANDLER_MEETS_THE_LOCK], capture_output=True,
                          text=True, timeout=30)
    assert done.stdout.split() == ["deferred", "raised", str(int(signal.SIGTERM))], done
