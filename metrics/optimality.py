"""Optimality gap: how far each driver's energy is from the clairvoyant oracle's (the least any
driver could have used, `replay.sim.oracle`), on the same distance in the same time.

``gap_pct = 100 (e_driver - e_oracle) / e_driver`` with ``e`` the end-state-normalised net
battery energy per km (`planner.end_state`), i.e. the share of the driver's energy that the best
possible profile would not have spent. A driver is comparable only if it covered the oracle's
distance (within `DISTANCE_TOL`) in the oracle's time (within `TIME_TOL_S`): the oracle is
matched to one driver (``--oracle-match``); the others get a null gap and the reason.
"""

from __future__ import annotations

from typing import Any

from planner.end_state import normalised_net_kwh
from planner.vehicle import Vehicle

DISTANCE_TOL = 0.01  # relative
TIME_TOL_S = 1.0


def normalised_wh_per_km(energy: dict[str, Any], v_end: float, vehicle: Vehicle) -> float | None:
    """End-state-normalised net Wh per km of one driver's metrics ``energy`` section."""
    net, dist = energy.get("net_kwh"), energy.get("distance_m")
    if net is None or not dist:
        return None
    return normalised_net_kwh(net, v_end, vehicle) * 1e6 / dist


def optimality_gap(drivers: dict[str, dict[str, Any]], v_end: dict[str, float],
                   oracle_info: dict[str, Any] | None, vehicle: Vehicle) -> dict[str, Any]:
    """``{"gap_pct": {driver: pct or None}, "reasons": {driver: why null}, "oracle_match": ...,
    "oracle_normalised_wh_per_km": ..., "clairvoyant": True}``; metrics.json carries
    ``gap_pct`` as ``comparison.optimality_gap`` and the rest as ``comparison.optimality``.

    ``drivers``: metrics.json's per-driver sections; ``v_end``: each driver's final speed;
    ``oracle_info``: run.json's ``oracle`` entry (``{"ok", "match", "reason", ...}``)."""
    others = [d for d in drivers if d != "oracle"]
    out: dict[str, Any] = {"gap_pct": {}, "reasons": {},
                           "oracle_match": (oracle_info or {}).get("match"),
                           "clairvoyant": True}
    if "oracle" not in drivers:
        why = (oracle_info or {}).get("reason") or "the oracle was not run"
        for d in others:
            out["gap_pct"][d] = None
            out["reasons"][d] = f"no oracle: {why}"
        return out
    o = drivers["oracle"]
    e_o = normalised_wh_per_km(o["energy"], v_end.get("oracle", 0.0), vehicle)
    d_o, t_o = o["progress"]["distance_m"], o["progress"]["duration_s"]
    out["oracle_normalised_wh_per_km"] = e_o
    for d in others:
        p = drivers[d]["progress"]
        if abs(p["distance_m"] - d_o) > DISTANCE_TOL * d_o:
            out["gap_pct"][d] = None
            out["reasons"][d] = (f"not comparable: covered {p['distance_m']:.0f} m, the oracle "
                                 f"{d_o:.0f} m (matched to {out['oracle_match']})")
            continue
        if abs(p["duration_s"] - t_o) > TIME_TOL_S:
            out["gap_pct"][d] = None
            out["reasons"][d] = (f"not comparable: took {p['duration_s']:.1f} s, the oracle "
                                 f"{t_o:.1f} s (matched to {out['oracle_match']})")
            continue
        e_d = normalised_wh_per_km(drivers[d]["energy"], v_end.get(d, 0.0), vehicle)
        if e_d is None or e_o is None or e_d <= 0:
            out["gap_pct"][d] = None
            out["reasons"][d] = "no positive normalised energy to compare"
            continue
        out["gap_pct"][d] = 100.0 * (e_d - e_o) / e_d
    return out


def gap_closed(drivers: dict[str, dict[str, Any]], v_end: dict[str, float], opt: dict[str, Any],
               vehicle: Vehicle, reference: str = "baseline") -> dict[str, Any]:
    """How much of the reference driver's (the baseline's) normalised-energy gap to the oracle
    each other planner closes: ``100 (e_ref - e_d) / (e_ref - e_oracle)`` with ``e`` the
    end-state-normalised Wh/km (`normalised_wh_per_km`) and ONE oracle, the one of ``opt``
    (`optimality_gap`'s result). Time-matched by construction: a driver counts only when both it
    and the reference are comparable to the oracle (its distance in its time, `optimality_gap`'s
    rule), i.e. both drove the same distance in the same time; otherwise null with the reason.
    100 % = as good as the clairvoyant bound, 0 % = no better than the reference, negative =
    worse. ``{"pct": {driver: pct or None}, "reasons": {...}, "reference": reference}``."""
    out: dict[str, Any] = {"pct": {}, "reasons": {}, "reference": reference}
    gaps, why = opt.get("gap_pct", {}), opt.get("reasons", {})
    e_o = opt.get("oracle_normalised_wh_per_km")
    for d in drivers:
        if d in ("oracle", "logged", reference):
            continue
        if reference not in drivers:
            out["pct"][d], out["reasons"][d] = None, f"no {reference} driver"
        elif gaps.get(reference) is None:
            out["pct"][d], out["reasons"][d] = None, f"{reference}: {why.get(reference, 'no optimality gap')}"
        elif gaps.get(d) is None:
            out["pct"][d], out["reasons"][d] = None, f"{d}: {why.get(d, 'no optimality gap')}"
        else:
            e_r = normalised_wh_per_km(drivers[reference]["energy"], v_end.get(reference, 0.0), vehicle)
            e_d = normalised_wh_per_km(drivers[d]["energy"], v_end.get(d, 0.0), vehicle)
            if e_r is None or e_d is None or e_o is None or e_r - e_o <= 0:
                out["pct"][d], out["reasons"][d] = None, f"{reference} is not above the oracle"
            else:
                out["pct"][d] = 100.0 * (e_r - e_d) / (e_r - e_o)
    return out


def oracle_sentences(metrics: dict[str, Any]) -> list[str]:
    """Report sentences on the oracle and the optimality gaps (none when no oracle was asked for)."""
    comp = metrics.get("comparison", {})
    if "optimality_gap" not in comp:
        return []
    opt = comp.get("optimality", {})
    o = metrics.get("drivers", {}).get("oracle")
    if o is None:
        why = next(iter(opt.get("reasons", {}).values()), "not run")
        return [f"Energy-optimal oracle: missing ({why})."]
    e, p = o["energy"], o["progress"]
    s = (f"Energy-optimal oracle (clairvoyant: it knew the whole signal schedule and every lead "
         f"vehicle's motion in advance; matched to {opt.get('oracle_match')}): "
         f"{e['wh_per_km']:.1f} Wh/km ({e['net_kwh']:.3f} kWh) over {p['distance_m'] / 1e3:.2f} km "
         f"in {p['duration_s']:.1f} s")
    if opt.get("oracle_normalised_wh_per_km") is not None:
        s += f", end-state normalised {opt['oracle_normalised_wh_per_km']:.1f} Wh/km"
    gaps = []
    for d, g in comp["optimality_gap"].items():
        gaps.append(f"{d} {g:.1f}%" if g is not None else f"{d} n/a ({opt['reasons'].get(d)})")
    out = [s + ". Optimality gap (share of the driver's normalised energy the best profile would "
           "not have spent): " + "; ".join(gaps) + "."]
    closed = comp.get("gap_closed") or {}
    if closed:
        why = opt.get("gap_closed", {}).get("reasons", {})
        parts = [f"{d} {g:.1f}%" if g is not None else f"{d} n/a ({why.get(d)})" for d, g in closed.items()]
        out.append("Share of the baseline's normalised-energy gap to the oracle closed, "
                   "(e_baseline - e) / (e_baseline - e_oracle), same time and distance: " + "; ".join(parts) + ".")
    return out
