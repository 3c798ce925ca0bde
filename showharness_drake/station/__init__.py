"""Stations: the simulated one (sim_station) and, later, hardware ones; both
expose the port contract in station/ports.py."""
