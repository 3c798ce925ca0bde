"""Stall the whole Python process, as the OS or a long native call would."""

from __future__ import annotations

import sys
import time


def hold_the_gil(seconds: float) -> None:
    """Keep the GIL in the calling thread for `seconds`: with the switch
    interval longer than that, no other Python thread (a driver's I/O thread,
    the SDK's reader, a test double) runs until this returns."""
    interval = sys.getswitchinterval()
    sys.setswitchinterval(seconds + 1.0)
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pass
    finally:
        sys.setswitchinterval(interval)
