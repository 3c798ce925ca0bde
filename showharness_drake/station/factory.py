"""make_station: the one call that builds a scenario's station, simulated or hardware.

A scenario that names drivers (scenario.is_hardware) gets a HardwareStation
over them; any other gets the simulated station. Both expose the port
contract of station/ports.py (the hardware one without the privileged ports),
as their `diagram`, with their `camera_names`.
"""

from __future__ import annotations

from showharness_drake.scenario import Scenario


def make_station(scenario: Scenario, meshcat=None):
    """A SimStation, or a HardwareStation whose drivers are built but not yet
    connected (the driver libraries are imported only here, only for them)."""
    if scenario.is_hardware:
        if meshcat is not None:
            raise ValueError("meshcat draws the simulation; a hardware station has none")
        from showharness_drake.station.hardware.station import build_hardware_station
        return build_hardware_station(scenario)
    from showharness_drake.station.sim_station import build_sim_station
    return build_sim_station(scenario, meshcat=meshcat)
