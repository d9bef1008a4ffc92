"""End-state normalisation: credit a driver for the kinetic energy it still carries at the end.

A replay ends with each driver at its own speed. A driver that stops at the end has already
turned its kinetic energy back into battery energy (or lost it to friction); one that "arrives"
at 30 m/s still holds it. Comparing raw net energy would book that held energy as spent. The
normalised net energy subtracts what the final kinetic energy would return to the battery if the
car then braked to a stop by regeneration alone, along a_dec_opt (regenerating at the
constant wheel power P_m = ``p_m_w``, all inside the regen band):

    net_kwh_normalised = net_kwh - eta_regen(P_m) * 0.5 * m_i * v_end^2

with m_i the inertial mass (the wheels' rotating energy comes back too) and eta_regen the
wheel -> battery efficiency at P_m (`planner.energy.regen_efficiency_at`: the constant
``regen_efficiency``, or transmission x motor map, and the battery model's charging loss).

One definition, used by the metrics, the sweep and the oracle, so all of them score a driver the
same way.
"""

from __future__ import annotations

import numpy as np

from planner.energy import regen_efficiency_at
from planner.vehicle import Vehicle

_J_PER_KWH = 3.6e6


def end_kinetic_kwh(v_end_mps: float, vehicle: Vehicle) -> float:
    """Kinetic energy 0.5 m_i v^2 at the end of a drive, kWh, rotating wheels included
    (m_i = `Vehicle.inertial_mass_kg`; speeds below 0 count as 0)."""
    v = max(float(v_end_mps), 0.0)
    return 0.5 * vehicle.inertial_mass_kg * v * v / _J_PER_KWH


def recoverable_end_kwh(v_end_mps: float, vehicle: Vehicle) -> float:
    """Battery energy a regenerative stop from ``v_end_mps`` would return, kWh."""
    return regen_efficiency_at(vehicle.p_m_w, vehicle) * end_kinetic_kwh(v_end_mps, vehicle)


def recoverable_end_kwh_many(v_end_mps: np.ndarray, vehicle: Vehicle) -> np.ndarray:
    """`recoverable_end_kwh` of every speed in ``v_end_mps`` at once (the oracle's final step
    scores thousands of end speeds per stage)."""
    v = np.maximum(np.asarray(v_end_mps, dtype=float), 0.0)
    return regen_efficiency_at(vehicle.p_m_w, vehicle) * 0.5 * vehicle.inertial_mass_kg * v * v / _J_PER_KWH


def normalised_net_kwh(net_kwh: float, v_end_mps: float, vehicle: Vehicle) -> float:
    """Net battery energy minus what the final kinetic energy would return through regen, kWh."""
    return float(net_kwh) - recoverable_end_kwh(v_end_mps, vehicle)
