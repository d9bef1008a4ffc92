"""Energy of each driver under every scoring model (`planner.scoring`), and how much of EHMPP's
saving depends on the paper's regen assumption.

The results table holds one power split (the vehicle as given, i.e. the ``paper`` model); each
model's energy is recomputed here from the executed (t, v, grade) with the same integration rule
as `metrics.energy.physical_energy`, so the table keeps one schema.
"""

from __future__ import annotations

from typing import Any

import polars as pl

from metrics.compare import PAIRS, delta
from metrics.energy import driver_slices, piecewise_trace
from planner.end_state import normalised_net_kwh
from planner.scoring import SCORING_MODELS, trace
from planner.vehicle import Vehicle


def scoring_energy(df: pl.DataFrame, vehicle: Vehicle) -> dict[str, dict[str, dict[str, float]]]:
    """Per driver and model: net/traction/regen/friction/battery-loss kWh, Wh/km, the end-state
    normalised net kWh (`planner.end_state`), distance and trip time. ``df`` sorted by driver
    then tick."""
    v_all = df["v"].to_numpy()
    out: dict[str, dict[str, dict[str, float]]] = {}
    for drv, sl in driver_slices(df):
        per: dict[str, dict[str, float]] = {}
        v_end = float(v_all[sl][-1]) if sl.stop > sl.start else 0.0
        for name in SCORING_MODELS:
            e = piecewise_trace(df, sl, lambda t, v, g, name=name: trace(name, t, v, None, g, vehicle))
            per[name] = {"net_kwh": e.net_kwh, "wh_per_km": e.wh_per_km,
                         "normalised_net_kwh": normalised_net_kwh(e.net_kwh, v_end, vehicle),
                         "traction_kwh": e.traction_kwh, "regen_kwh": e.regen_kwh,
                         "friction_kwh": e.friction_kwh, "battery_loss_kwh": e.battery_loss_kwh,
                         "distance_m": e.distance_m, "duration_s": e.duration_s}
        out[drv] = per
    return out


def _saving(a: dict[str, Any], b: dict[str, Any], key: str) -> float | None:
    """Relative saving of driver ``a`` against ``b`` on ``key`` (positive = a uses less)."""
    x, y = a.get(key), b.get(key)
    if x is None or y is None or not y:
        return None
    return (float(y) - float(x)) / abs(float(y))


def scoring_comparison(scoring: dict[str, dict[str, dict[str, float]]]) -> dict[str, Any]:
    """Per pair ``"<a>_vs_<b>"`` and model: deltas of net kWh, Wh/km and normalised net kWh;
    plus ``regen_assumption``: EHMPP's relative Wh/km saving against the baseline under each
    model and the share of the paper-model saving that the physical model does not confirm,
    ``(saving_paper - saving_physical) / saving_paper`` (None unless EHMPP saves under paper)."""
    out: dict[str, Any] = {}
    for a, b in PAIRS:
        if a not in scoring or b not in scoring:
            continue
        out[f"{a}_vs_{b}"] = {
            name: {key: delta(scoring[a][name].get(key), scoring[b][name].get(key))
                   for key in ("net_kwh", "wh_per_km", "normalised_net_kwh")}
            for name in SCORING_MODELS}
    if "ehmpp" in scoring and "baseline" in scoring:
        e, b = scoring["ehmpp"], scoring["baseline"]
        sav = {name: _saving(e[name], b[name], "wh_per_km") for name in SCORING_MODELS}
        norm = {name: _saving(e[name], b[name], "normalised_net_kwh") for name in SCORING_MODELS}
        paper, phys = sav.get("paper"), sav.get("physical")
        share = (paper - phys) / paper if paper is not None and phys is not None and paper > 0 else None
        out["regen_assumption"] = {
            "wh_per_km_saving": sav, "normalised_net_saving": norm,
            "saving_share_from_paper_regen_assumption": share,
            "trip_time_delta_s": delta(e["paper"]["duration_s"], b["paper"]["duration_s"])["delta"]}
    return out
