"""Simulated peers for rehearsing `showharness run` on one machine: a
CAN-level Piper (piper_can.py) and the rehearsal scenarios that point a
hardware scenario's drivers at them (rehearsal.py). `showharness double`
starts them; the tests use the same classes."""
