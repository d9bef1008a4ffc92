"""Scoring model ``physical``: regen at any deceleration, up to the motor's limits.

An EV's motor regenerates whatever braking torque it is asked for up to its force and power
limits (FASTSim 3.1 models it so; one-pedal driving relies on it); nothing physical stops it
below 0.5 m/s^2. The model drops the band's lower edge (``regen_min_decel_mps2 = 0``) and keeps
every other parameter, the regen force cap ``regen_max_decel_mps2`` and power cap
``max_regen_power_w`` included.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

from planner.vehicle import Vehicle

NAME = "physical"
DESCRIPTION = "regen at any deceleration up to the motor's force and power limits (as FASTSim)"


@lru_cache(maxsize=64)
def scoring_vehicle(vehicle: Vehicle) -> Vehicle:
    """The vehicle with no lower edge on its regen band (cached: vehicles are frozen)."""
    if vehicle.regen_min_decel_mps2 == 0.0:
        return vehicle
    return replace(vehicle, regen_min_decel_mps2=0.0)
