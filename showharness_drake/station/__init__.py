"""Stations: the simulated one (sim_station) and the hardware one
(hardware/station.py); both expose the port contract in station/ports.py, and
factory.make_station builds whichever a scenario describes."""
