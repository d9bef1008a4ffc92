"""Scoring model ``paper``: the vehicle as given, regen band and all.

The paper (section V) assumes regeneration cannot engage below 0.5 m/s^2 of deceleration; the
vehicle's ``regen_min_decel_mps2`` carries that edge (read on the brake demand, see
`planner.energy`), and braking below it is booked as friction loss.
"""

from __future__ import annotations

from planner.vehicle import Vehicle

NAME = "paper"
DESCRIPTION = "regen cannot engage below the band's lower edge (the paper's 0.5 m/s^2)"


def scoring_vehicle(vehicle: Vehicle) -> Vehicle:
    """The vehicle unchanged: its regen band is the paper's assumption."""
    return vehicle
