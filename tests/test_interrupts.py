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
