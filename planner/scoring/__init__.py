"""Scoring models: how the energy of an executed motion is booked at the battery.

One module per model, one signature, one registry (qpsolvers' shape). A model is a view of the
vehicle's powertrain: ``scoring_vehicle(vehicle) -> Vehicle`` returns the vehicle as that
model's energy accounting sees it, and the shared `planner.energy` model does the rest, so both
models use the same road load, efficiency map, rotating inertia and battery model and differ
only in what they assume about regeneration:

* ``paper``: regen cannot engage below the regen band's lower edge (``regen_min_decel_mps2``,
  the paper's 0.5 m/s^2 of brake demand); gentler braking is friction loss.
* ``physical``: regen at any deceleration, up to the motor's force and power limits, as in
  FASTSim and in EVs with one-pedal driving.

The planners' targets stay the paper's (`planner.targets` reads the vehicle as given); only the
accounting changes. `split` and `trace` run a model by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType
from typing import Callable

import numpy as np

from planner.energy import EnergySummary, PowerSplit, power_split, trace_energy
from planner.errors import UserError
from planner.scoring import paper, physical
from planner.vehicle import Vehicle, load_vehicle

ArrayLike = float | np.ndarray


@dataclass(frozen=True)
class ScoringModel:
    """One registered model: its name, a one-line description, and its vehicle view."""

    name: str
    description: str
    scoring_vehicle: Callable[[Vehicle], Vehicle]


def _register(module: ModuleType) -> ScoringModel:
    return ScoringModel(module.NAME, module.DESCRIPTION, module.scoring_vehicle)


SCORING_MODELS: dict[str, ScoringModel] = {m.NAME: _register(m) for m in (paper, physical)}
DEFAULT_SCORING = "paper"


def scoring_model(name: str) -> ScoringModel:
    """The registered model ``name``; `UserError` naming the known ones otherwise."""
    try:
        return SCORING_MODELS[name]
    except KeyError:
        raise UserError("scoring", f"unknown scoring model {name!r}; known: "
                                   f"{', '.join(SCORING_MODELS)}") from None


def split(name: str, v: ArrayLike, a: ArrayLike, grade: ArrayLike, vehicle: Vehicle) -> PowerSplit:
    """`planner.energy.power_split` of (v, a, grade) under scoring model ``name``."""
    return power_split(v, a, grade, scoring_model(name).scoring_vehicle(vehicle))


def trace(name: str, t: ArrayLike, v: ArrayLike, a: ArrayLike | None = None,
          grade: ArrayLike | None = None, vehicle: Vehicle | None = None) -> EnergySummary:
    """`planner.energy.trace_energy` of a trace under scoring model ``name`` (vehicle None =
    the default preset)."""
    veh = load_vehicle(None) if vehicle is None else vehicle
    return trace_energy(t, v, a, grade, vehicle=scoring_model(name).scoring_vehicle(veh))
