"""EHMPP vs baseline vs logged: absolute and relative deltas of the scalar metrics, and the
headline: the energy change (end-state normalised: `planner.end_state`) beside the trip-time
change, and the paper's metric (relative change of the share of deceleration time below the
regen band; the paper reports -11.74 %)."""

from __future__ import annotations

from typing import Any

PAPER_BELOW_BAND_REL_CHANGE = -0.1174

# (section, key) of every compared scalar; lower is better unless listed in HIGHER_IS_BETTER
COMPARED: tuple[tuple[str, str], ...] = (
    ("energy", "net_kwh_normalised"), ("energy", "wh_per_km_normalised"), ("energy", "end_kinetic_kwh"),
    ("energy", "net_kwh"), ("energy", "wh_per_km"), ("energy", "traction_kwh"),
    ("energy", "regen_kwh"), ("energy", "friction_kwh"), ("energy", "aux_kwh"), ("energy", "battery_loss_kwh"), ("energy", "proxy"),
    ("regen_band", "below"), ("regen_band", "inside"), ("regen_band", "above"),
    ("progress", "duration_s"), ("progress", "distance_m"), ("progress", "mean_speed_mps"),
    ("progress", "end_speed_mps"),
    ("safety", "collisions"), ("safety", "min_gap_m"), ("safety", "min_ttc_s"),
    ("safety", "red_violations"),
    ("comfort", "max_abs_jerk"), ("comfort", "rms_jerk"), ("comfort", "max_accel"),
    ("comfort", "max_decel"),
)
PAIRS = (("ehmpp", "baseline"), ("ehmpp", "logged"), ("baseline", "logged"))


def delta(a: Any, b: Any) -> dict[str, Any]:
    """``{a, b, delta: a - b, rel: (a - b) / |b|}`` with nulls where undefined."""
    if a is None or b is None or isinstance(a, bool) or isinstance(b, bool):
        return {"a": a, "b": b, "delta": None, "rel": None}
    d = float(a) - float(b)
    return {"a": a, "b": b, "delta": d, "rel": d / abs(float(b)) if float(b) != 0 else None}


def compare(drivers: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Comparison section of metrics.json: per pair ``"<a>_vs_<b>"`` the deltas of every
    compared scalar, plus ``headline``: EHMPP vs baseline, the relative change of the normalised
    net energy and Wh/km (``net_energy_rel_change``, ``wh_per_km_rel_change``; the raw ones
    under ``*_raw``) with the trip-time change beside them (``trip_time_delta_s``,
    ``trip_time_rel_change``), and the below-band share."""
    out: dict[str, Any] = {}
    for a, b in PAIRS:
        if a not in drivers or b not in drivers:
            continue
        out[f"{a}_vs_{b}"] = {f"{sec}.{key}": delta(drivers[a][sec].get(key), drivers[b][sec].get(key))
                              for sec, key in COMPARED}
    head: dict[str, Any] = {"paper_below_band_rel_change": PAPER_BELOW_BAND_REL_CHANGE}
    if "ehmpp" in drivers and "baseline" in drivers:
        e, b = drivers["ehmpp"], drivers["baseline"]
        head["below_band_rel_change"] = delta(e["regen_band"]["below"], b["regen_band"]["below"])["rel"]
        head["below_band_ehmpp"] = e["regen_band"]["below"]
        head["below_band_baseline"] = b["regen_band"]["below"]
        for key, raw in (("net_energy_rel_change", "net_kwh"), ("wh_per_km_rel_change", "wh_per_km")):
            norm = f"{raw}_normalised"
            head[key] = delta(e["energy"].get(norm, e["energy"][raw]), b["energy"].get(norm, b["energy"][raw]))["rel"]
            head[f"{key}_raw"] = delta(e["energy"][raw], b["energy"][raw])["rel"]
        trip = delta(e["progress"]["duration_s"], b["progress"]["duration_s"])
        head["trip_time_delta_s"] = trip["delta"]
        head["trip_time_rel_change"] = trip["rel"]
    out["headline"] = head
    return out
