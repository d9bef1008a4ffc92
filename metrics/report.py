"""The report of a replay: comparison table, figures and a plain-language summary of the
trade-off, as Markdown, JSON or self-contained HTML (figures embedded as data URIs); plus the
short terminal table of `ehmpp replay` (the summary over several logs is `metrics.fleet`)."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any, Callable

from metrics.optimality import oracle_sentences
from metrics.gaps import excluded_lines

DRIVERS = ("ehmpp", "baseline", "logged")


def _get(m: dict[str, Any], path: str) -> Any:
    cur: Any = m
    for k in path.split("."):
        if not isinstance(cur, dict) or k not in cur:
            return None
        cur = cur[k]
    return cur


def _num(fmt: str, scale: float = 1.0) -> Callable[[Any], str]:
    def f(x: Any) -> str:
        if x is None:
            return "-"
        if isinstance(x, bool):
            return "yes" if x else "no"
        return format(float(x) * scale, fmt)
    return f


# (label, path in a driver's metrics, formatter, delta formatter scale, in the terminal table)
ROWS: tuple[tuple[str, str, Callable[[Any], str], bool], ...] = (
    ("Energy, end-state normalised (Wh/km)", "energy.wh_per_km_normalised", _num(".1f"), True),
    ("Trip time (s)", "progress.duration_s", _num(".1f"), True),
    ("Net battery energy, end-state normalised (kWh)", "energy.net_kwh_normalised", _num(".3f"), False),
    ("Energy, raw (Wh/km)", "energy.wh_per_km", _num(".1f"), False),
    ("Net battery energy, raw (kWh)", "energy.net_kwh", _num(".3f"), True),
    ("Kinetic energy at the end (kWh)", "energy.end_kinetic_kwh", _num(".3f"), False),
    ("End speed (km/h)", "progress.end_speed_mps", _num(".1f", 3.6), False),
    ("Traction (kWh)", "energy.traction_kwh", _num(".3f"), False),
    ("Regen recovered (kWh)", "energy.regen_kwh", _num(".3f"), False),
    ("Friction-brake loss (kWh)", "energy.friction_kwh", _num(".3f"), False),
    ("Auxiliary (kWh)", "energy.aux_kwh", _num(".3f"), False),
    ("Battery I^2 R loss (kWh)", "energy.battery_loss_kwh", _num(".3f"), False),
    ("Energy, physical scoring (Wh/km)", "energy.scoring.physical.wh_per_km", _num(".1f"), True),
    ("Proxy energy, integral of abs(a) v dt (J/kg)", "energy.proxy", _num(".0f"), False),
    ("Distance (km)", "progress.distance_m", _num(".3f", 1e-3), True),
    ("Mean speed (km/h)", "progress.mean_speed_mps", _num(".1f", 3.6), False),
    ("Decel time below regen band (%)", "regen_band.below", _num(".1f", 100), True),
    ("Decel time in regen band (%)", "regen_band.inside", _num(".1f", 100), False),
    ("Decel time above regen band (%)", "regen_band.above", _num(".1f", 100), False),
    ("Min gap (m)", "safety.min_gap_m", _num(".1f"), True),
    ("Min clearance, footprint to footprint (m)", "safety.min_clearance_m", _num(".2f"), True),
    ("Min TTC (s)", "safety.min_ttc_s", _num(".1f"), False),
    ("Near misses (ticks: TTC < 1 s or clearance < 0.3 m, moving)", "safety.near_misses", _num(".0f"), True),
    ("Emergency brakes (events)", "safety.emergency_brakes", _num(".0f"), True),
    ("Collisions caused by the ego", "safety.collisions", _num(".0f"), True),
    ("Contacts by recorded traffic (non-reactive replay)", "safety.contacts_by_recorded_traffic", _num(".0f"), True),
    ("Red-signal violations", "safety.red_violations", _num(".0f"), True),
    ("Max abs jerk (m/s^3)", "comfort.max_abs_jerk", _num(".2f"), True),
    ("RMS jerk (m/s^3)", "comfort.rms_jerk", _num(".2f"), False),
    ("Max accel (m/s^2)", "comfort.max_accel", _num(".2f"), False),
    ("Max decel (m/s^2)", "comfort.max_decel", _num(".2f"), False),
    ("Completed", "progress.completed", _num(""), True),
    ("Behind the log at its end (m)", "progress.behind_m", _num(".1f"), False),
    ("Fallbacks (relaxed + stop)", "health.fallbacks.total", _num(".0f"), False),
    ("Cycle time median (ms)", "health.cycle_ms_median", _num(".1f"), False),
    ("Cycle time p99 (ms)", "health.cycle_ms_p99", _num(".1f"), False),
)


def _delta_text(a: Any, b: Any, fmt: Callable[[Any], str], path: str) -> str:
    if a is None or b is None or isinstance(a, bool) or isinstance(b, bool):
        return "-"
    d = float(a) - float(b)
    if path.startswith("regen_band."):
        rel = f" ({d / b * 100:+.1f}% rel)" if b else ""
        return f"{d * 100:+.1f} pt{rel}"
    rel = f" ({d / abs(b) * 100:+.1f}%)" if b else ""
    return f"{'+' if d >= 0 else '-'}{fmt(abs(d))}{rel}"


def safety_margin_sentences(drivers: dict[str, Any]) -> list[str]:
    """The summary's line on safety margins: per driver min clearance, min TTC, near misses and
    emergency brakes (nothing for a results table without those numbers)."""
    parts = []
    for d, m in drivers.items():
        s = m["safety"]
        if s.get("min_clearance_m") is None and not s.get("near_misses") and not s.get("emergency_brakes"):
            continue
        clear = f"{s['min_clearance_m']:.2f} m" if s.get("min_clearance_m") is not None else "-"
        ttc = f"{s['min_ttc_s']:.1f} s" if s.get("min_ttc_s") is not None else "-"
        parts.append(f"{d} min clearance {clear}, min TTC {ttc}, {s.get('near_misses', 0)} near-miss tick(s), "
                     f"{s.get('emergency_brakes', 0)} emergency brake(s)")
    return ["Safety margins (footprint to footprint): " + "; ".join(parts) + "."] if parts else []


def comparison_rows(metrics: dict[str, Any], terminal: bool = False) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the comparison table; the last column is EHMPP minus baseline. Users'
    planners (``--planner``) get a column each, after the built-ins and before the logged driver."""
    present = metrics["drivers"]
    drv = ([d for d in DRIVERS if d in present and d != "logged"] + [d for d in present if d not in DRIVERS]
           + (["logged"] if "logged" in present else []))
    both = "ehmpp" in drv and "baseline" in drv
    header = ["metric", *drv] + (["EHMPP vs baseline"] if both else [])
    rows = []
    for label, path, fmt, in_term in ROWS:
        if terminal and not in_term:
            continue
        vals = [_get(metrics["drivers"][d], path) for d in drv]
        if all(v is None for v in vals) and path.startswith("health"):
            continue
        row = [label, *(fmt(v) for v in vals)]
        if both:
            row.append(_delta_text(_get(metrics["drivers"]["ehmpp"], path),
                                   _get(metrics["drivers"]["baseline"], path), fmt, path))
        rows.append(row)
    return header, rows


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def text_table(header: list[str], rows: list[list[str]]) -> str:
    """A plain fixed-width table for the terminal."""
    w = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    fmt = lambda r: "  ".join(str(c).ljust(w[i]) if i == 0 else str(c).rjust(w[i]) for i, c in enumerate(r))  # noqa: E731
    return "\n".join([fmt(header), "  ".join("-" * x for x in w), *map(fmt, rows)])


def _pct(x: float) -> str:
    return f"{abs(x) * 100:.1f}%"


NORMALISATION_NOTE = ("Energy is end-state normalised: each driver is credited with what its kinetic "
                      "energy at the end would return to the battery through regen (at the vehicle's "
                      "regen efficiency) if it then braked to a stop, so a driver still moving at the "
                      "end is not booked for energy it still holds.")


def tradeoff_sentence(metrics: dict[str, Any]) -> str | None:
    """EHMPP vs baseline: the energy change and the trip-time change in one sentence, and what
    it means when the trip times differ (None without both planners)."""
    D = metrics["drivers"]
    if "ehmpp" not in D or "baseline" not in D:
        return None
    e, b = D["ehmpp"], D["baseline"]
    we, wb = e["energy"].get("wh_per_km_normalised"), b["energy"].get("wh_per_km_normalised")
    te, tb = e["progress"]["duration_s"], b["progress"]["duration_s"]
    if we is None or not wb or not tb:
        return None
    de, dt = (we - wb) / abs(wb), (te - tb) / tb
    s = (f"EHMPP vs baseline: {de * 100:+.1f}% energy per km at {dt * 100:+.1f}% trip time "
         f"({we:.1f} vs {wb:.1f} Wh/km end-state normalised, {te:.0f} vs {tb:.0f} s)")
    incomplete = [d for d in ("ehmpp", "baseline") if not D[d]["progress"].get("completed", True)]
    if incomplete:
        s += (f"; {' and '.join(incomplete)} did not finish within the log, so its trip time is the "
              "log's and its distance shorter")
    if de < 0 and dt > 0.02:
        s += (": the saving is partly or mostly bought by driving slower; `ehmpp sweep` gives the "
              "saving at equal trip time")
    elif de < 0 and dt < -0.02:
        s += ": less energy and a shorter trip"
    elif abs(dt) <= 0.02:
        s += ": at (nearly) the same trip time"
    return s + "."


def plain_summary(metrics: dict[str, Any], sweep_sentence: str | None = None) -> list[str]:
    """Sentences describing the trade-off, generated from the numbers; ``sweep_sentence`` (the
    time-matched saving of a matching sweep, `metrics.sweep_summary.time_matched_sentence`)
    leads when given."""
    D = metrics["drivers"]
    out: list[str] = [sweep_sentence] if sweep_sentence else []
    if "ehmpp" in D and "baseline" in D:
        e, b = D["ehmpp"], D["baseline"]
        head = tradeoff_sentence(metrics)
        if head:
            out.append(head)
        out.append(NORMALISATION_NOTE)
        ne, nb = e["energy"]["net_kwh"], b["energy"]["net_kwh"]
        if ne is not None and nb:
            out.append(f"Raw net battery energy (not normalised): EHMPP {ne:.3f} kWh vs baseline {nb:.3f} kWh "
                       f"({(ne - nb) / abs(nb) * 100:+.1f}%), ending at "
                       f"{(e['progress'].get('end_speed_mps') or 0) * 3.6:.0f} vs "
                       f"{(b['progress'].get('end_speed_mps') or 0) * 3.6:.0f} km/h.")
        be, bb = e["regen_band"]["below"], b["regen_band"]["below"]
        if be is not None and bb is not None:
            s = (f"Share of deceleration time below the regen band (regen cannot engage): EHMPP "
                 f"{be * 100:.1f}% vs baseline {bb * 100:.1f}%")
            if bb > 0:
                s += f", a relative change of {(be - bb) / bb * 100:+.1f}% (the paper reports -11.74%)"
            out.append(s + ".")
        sd = metrics["comparison"].get("same_distance") or {}
        sn = sd.get("net_kwh_normalised") or sd.get("net_kwh") or {}
        if sd.get("distance_m") and sn.get("ehmpp") is not None and sn.get("baseline"):
            se, sb = sn["ehmpp"], sn["baseline"]
            out.append(f"Over the {sd['distance_m'] / 1e3:.2f} km every driver covered: EHMPP {se:.3f} kWh vs "
                       f"baseline {sb:.3f} kWh end-state normalised ({(se - sb) / abs(sb) * 100:+.1f}%), in "
                       f"{sd['time_s']['ehmpp']:.0f} vs {sd['time_s']['baseline']:.0f} s.")
        ra = regen_assumption_sentence(metrics)
        if ra:
            out.append(ra)
        re_, rb = e["energy"]["regen_kwh"], b["energy"]["regen_kwh"]
        fe, fb = e["energy"]["friction_kwh"], b["energy"]["friction_kwh"]
        out.append(f"Regeneration recovered {re_:.3f} kWh with EHMPP vs {rb:.3f} kWh with the baseline; "
                   f"friction brakes dissipated {fe:.3f} vs {fb:.3f} kWh.")
        je, jb = e["comfort"]["max_abs_jerk"], b["comfort"]["max_abs_jerk"]
        if je is not None and jb is not None:
            out.append(f"Comfort: max abs jerk {je:.2f} vs {jb:.2f} m/s^3, RMS jerk "
                       f"{e['comfort']['rms_jerk'] or 0:.2f} vs {b['comfort']['rms_jerk'] or 0:.2f} m/s^3.")
    bad = []
    for d, m in D.items():
        s = m["safety"]
        if s["collisions"] or s["red_violations"]:
            bad.append(f"{d}: {s['collisions']} collision(s) it caused, {s['red_violations']} red-signal violation(s)")
    if bad:
        out.append("Safety problems: " + "; ".join(bad) + ".")
    else:
        gaps = ", ".join(f"{d} {m['safety']['min_gap_m']:.1f} m" for d, m in D.items()
                         if m["safety"]["min_gap_m"] is not None)
        out.append("No collisions and no red-signal violations for any driver"
                   + (f"; minimum gap to the vehicle ahead: {gaps}." if gaps else "."))
    out.extend(safety_margin_sentences(D))
    hit = [f"{d} {m['safety'].get('contacts_by_recorded_traffic', 0)}" for d, m in D.items()
           if m["safety"].get("contacts_by_recorded_traffic")]
    if hit:
        out.append("Contacts caused by recorded traffic that cannot react to the replayed ego (a car "
                   "from behind, or a cut-in appearing on top of it): " + ", ".join(hit) + ".")
    for d, m in D.items():
        p = m["progress"]
        if not p.get("completed", True):
            out.append(f"{d} did NOT keep up: it was {p['behind_m']:.0f} m behind the recorded driver "
                       "when the log ended, so its energy covers a shorter distance (compare Wh/km).")
    if "logged" in D and "ehmpp" in D:
        wl, we = D["logged"]["energy"].get("wh_per_km_normalised"), D["ehmpp"]["energy"].get("wh_per_km_normalised")
        tl, te = D["logged"]["progress"]["duration_s"], D["ehmpp"]["progress"]["duration_s"]
        if wl and we is not None and tl:
            out.append(f"Against the recorded driver ({wl:.1f} Wh/km normalised, {tl:.0f} s), EHMPP's energy "
                       f"per km is {(we - wl) / wl * 100:+.1f}% at {(te - tl) / tl * 100:+.0f}% trip time.")
    out += oracle_sentences(metrics)
    if metrics.get("mode") == "open-loop":
        out.append("Open-loop mode: the planners did not drive; energy and progress are the recorded "
                   "path's, see the open-loop errors.")
    return out


SCORING_TEXT = {"paper": "paper (no regen below the band's lower edge)",
                "physical": "physical (regen at any deceleration, as FASTSim)"}


def scoring_rows(metrics: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the energy under each scoring model, per driver, with trip time."""
    header = ["driver", "scoring", "Wh/km", "net kWh", "net kWh, end-state normalised",
              "regen kWh", "friction kWh", "battery loss kWh", "trip time (s)"]
    rows = []
    for d in [d for d in DRIVERS if d in metrics["drivers"]] + [
            d for d in metrics["drivers"] if d not in DRIVERS]:
        for name, e in (_get(metrics["drivers"][d], "energy.scoring") or {}).items():
            rows.append([d, name, _num(".1f")(e.get("wh_per_km")), _num(".3f")(e.get("net_kwh")),
                         _num(".3f")(e.get("normalised_net_kwh")), _num(".3f")(e.get("regen_kwh")),
                         _num(".3f")(e.get("friction_kwh")), _num(".3f")(e.get("battery_loss_kwh")),
                         _num(".1f")(e.get("duration_s"))])
    return header, rows


def regen_assumption_sentence(metrics: dict[str, Any]) -> str | None:
    """How much of EHMPP's per-km saving against the baseline rests on the paper's regen
    assumption (None without both drivers)."""
    ra = _get(metrics, "comparison.scoring.regen_assumption")
    if not ra:
        return None
    sav = ra["wh_per_km_saving"]
    paper, phys = sav.get("paper"), sav.get("physical")
    if paper is None or phys is None:
        return None
    dt = ra.get("trip_time_delta_s")
    s = (f"Scoring models: EHMPP's energy per km is {_signed_saving(paper)} the baseline's under "
         f"the paper's regen assumption (no regen below the band's lower edge) and "
         f"{_signed_saving(phys)} it under physical scoring (regen at any deceleration, as "
         "FASTSim)")
    share = ra.get("saving_share_from_paper_regen_assumption")
    if share is not None:
        s += (f": {share * 100:.0f}% of the paper-scored saving depends on the paper's regen "
              "assumption")
    if dt is not None:
        s += f" (trip time {dt:+.1f} s)"
    return s + "."


def _signed_saving(x: float) -> str:
    return f"{_pct(x)} below" if x >= 0 else f"{_pct(x)} above"


def _scoring_md(metrics: dict[str, Any]) -> str:
    header, rows = scoring_rows(metrics)
    if not rows:
        return ""
    lines = ["## Energy under two scoring models", "",
             "The same executed motion, booked two ways: " + "; ".join(
                 f"**{v}**" for v in SCORING_TEXT.values()) + ". The planners' targets are the "
             "paper's under both.", "", markdown_table(header, rows), ""]
    cmp_ = _get(metrics, "comparison.scoring") or {}
    pair_rows = []
    for pair, models in cmp_.items():
        if pair == "regen_assumption":
            continue
        for name, deltas in models.items():
            w = deltas["wh_per_km"]
            pair_rows.append([pair.replace("_vs_", " vs "), name,
                              _num("+.1f")(w["delta"]), _num("+.1f", 100)(w["rel"]),
                              _num("+.3f")(deltas["normalised_net_kwh"]["delta"])])
    if pair_rows:
        lines += [markdown_table(["comparison", "scoring", "Wh/km delta", "Wh/km delta (%)",
                                  "normalised net kWh delta"], pair_rows), ""]
    sentence = regen_assumption_sentence(metrics)
    if sentence:
        lines += [sentence, ""]
    return "\n".join(lines)


def _open_loop_md(metrics: dict[str, Any]) -> str:
    rows = []
    for d, m in metrics["drivers"].items():
        for h, e in (m.get("open_loop") or {}).items():
            rows.append([d, h, f"{e['disp_mean_m']:.2f}", f"{e['disp_p95_m']:.2f}",
                         f"{e['speed_mae_mps']:.2f}", f"{e['speed_bias_mps']:+.2f}", str(e["n"])])
    if not rows:
        return ""
    return "\n## Open loop: plan vs recorded future\n\n" + markdown_table(
        ["driver", "horizon", "disp mean (m)", "disp p95 (m)", "speed MAE (m/s)", "speed bias (m/s)", "n"], rows) + "\n"


FIG_TITLES = {"fig_accel_histogram.png": "Acceleration distribution (paper Fig. 6)",
              "fig_power_energy.png": "Power and cumulative energy against distance (paper Fig. 7)",
              "fig_speed.png": "Speed profiles"}


def header_line(metrics: dict[str, Any], run_info: dict[str, Any], code: Callable[[str], str] = str) -> str:
    """The line under the title of every report format: log, vehicle, mode, window, route, dt
    (``code`` marks up the log path and vehicle name)."""
    win = run_info.get("window_s")
    return (f"Log {code(str(metrics.get('log')))}, vehicle {code(str(metrics.get('vehicle')))}, "
            f"mode {metrics.get('mode')}, "
            + (f"drive time {win[0]:.1f}-{win[1]:.1f} s, " if win else "")
            + f"route {run_info.get('route_length_m', 0) / 1e3:.2f} km, dt {run_info.get('dt')} s.")


def warnings(metrics: dict[str, Any]) -> list[str]:
    """What makes these numbers unfit for a comparison, loudly: degraded planners (fallbacks on
    more than `metrics.summary.DEGRADED_SHARE` of their ticks), data missing from the log
    (recovered, gaps, a shortened window)."""
    from replay.logs.coverage import data_warnings

    return ([f"WARNING: {r}." for r in (metrics.get("health") or {}).get("reasons", [])]
            + data_warnings(metrics.get("data")) + excluded_lines(metrics.get("data")))


def render_markdown(metrics: dict[str, Any], run_info: dict[str, Any], figures: list[str],
                    sweep_sentence: str | None = None) -> str:
    """report.md."""
    header, rows = comparison_rows(metrics)
    lines = [f"# EHMPP replay report: {run_info.get('log_name', metrics.get('log'))}", "",
             header_line(metrics, run_info, lambda x: f"`{x}`"), ""]
    for w in warnings(metrics):
        lines += [f"**{w}**", ""]
    lines += ["## Summary", ""]
    lines += [f"- {s}" for s in plain_summary(metrics, sweep_sentence)]
    lines += ["", "## Comparison", "", markdown_table(header, rows), "",
              "Deceleration time = steps with a < -0.05 m/s^2; the regen band is the vehicle's "
              f"{_get(next(iter(metrics['drivers'].values())), 'regen_band.band_mps2')} m/s^2. "
              "Energy: planner.energy model on the executed speed trace.", ""]
    sc = _scoring_md(metrics)
    if sc:
        lines.append(sc)
    ol = _open_loop_md(metrics)
    if ol:
        lines.append(ol)
    lines += ["## Figures", ""]
    for f in figures:
        lines += [f"![{FIG_TITLES.get(f, f)}]({f})", ""]
    return "\n".join(lines) + "\n"


def render_html(metrics: dict[str, Any], run_info: dict[str, Any], figures: list[str],
                base: Path | None, sweep_sentence: str | None = None) -> str:
    """Self-contained report.html (figures embedded as base64 PNG, no external resources)."""
    header, rows = comparison_rows(metrics)
    esc = html.escape
    th = "".join(f"<th>{esc(h)}</th>" for h in header)
    trs = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in rows)
    summ = "".join(f"<li>{esc(s)}</li>" for s in plain_summary(metrics, sweep_sentence))
    sc_head, sc_rows = scoring_rows(metrics)
    sc_html = ("<h2>Energy under two scoring models</h2><table><tr>"
               + "".join(f"<th>{esc(h)}</th>" for h in sc_head) + "</tr>"
               + "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in sc_rows)
               + "</table>") if sc_rows else ""
    imgs = []
    for f in figures:
        src = esc(f)
        if base is not None and (Path(base) / f).is_file():
            src = "data:image/png;base64," + base64.b64encode((Path(base) / f).read_bytes()).decode()
        imgs.append(f"<figure><img src=\"{src}\" alt=\"{esc(FIG_TITLES.get(f, f))}\">"
                    f"<figcaption>{esc(FIG_TITLES.get(f, f))}</figcaption></figure>")
    title = esc(f"EHMPP replay report: {run_info.get('log_name', metrics.get('log'))}")
    return (f"<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>{title}</title><style>"
            "body{font-family:sans-serif;max-width:1000px;margin:2em auto}table{border-collapse:collapse}"
            "td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}td:first-child{text-align:left}"
            "img{max-width:100%}</style></head><body>"
            f"<h1>{title}</h1><p>{header_line(metrics, run_info, lambda x: f'<code>{esc(x)}</code>')}</p>"
            + "".join(f"<p><strong>{esc(w)}</strong></p>" for w in warnings(metrics))
            + f"<h2>Summary</h2><ul>{summ}</ul>"
            f"<h2>Comparison</h2><table><tr>{th}</tr>{trs}</table>{sc_html}"
            f"<h2>Figures</h2>{''.join(imgs)}"
            "</body></html>\n")


def render(metrics: dict[str, Any], run_info: dict[str, Any], figures: list[str], fmt: str,
           base: Path | None = None, sweep_sentence: str | None = None) -> str:
    """The report in ``fmt`` (md | json | html); ``sweep_sentence`` leads the summary."""
    if fmt == "md":
        return render_markdown(metrics, run_info, figures, sweep_sentence)
    if fmt == "html":
        return render_html(metrics, run_info, figures, base, sweep_sentence)
    if fmt == "json":
        header, rows = comparison_rows(metrics)
        sc_head, sc_rows = scoring_rows(metrics)
        return json.dumps({"summary": plain_summary(metrics, sweep_sentence), "table": {"header": header, "rows": rows},
                           "scoring_table": {"header": sc_head, "rows": sc_rows},
                           "figures": figures, "metrics": metrics}, indent=2, allow_nan=False) + "\n"
    raise ValueError(fmt)


def terminal_report(metrics: dict[str, Any], sweep_sentence: str | None = None) -> str:
    """The short comparison printed at the end of `ehmpp replay`: the trade-off first (the
    time-matched saving of a matching sweep when there is one), then the table."""
    header, rows = comparison_rows(metrics, terminal=True)
    head = metrics["comparison"].get("headline", {})
    out = [f"{metrics.get('log')}"]
    out += [x for x in (sweep_sentence, tradeoff_sentence(metrics)) if x]
    out.append(text_table(header, rows))
    if any(c == "-" for r in rows for c in r[1:-1] if r[0] == "Min gap (m)"):
        out.append("-: no value (Min gap: no vehicle was seen ahead of that driver)")
    if head.get("below_band_rel_change") is not None:
        out.append(f"headline: below-band deceleration share {head['below_band_rel_change'] * 100:+.1f}% "
                   f"EHMPP vs baseline (paper: {head['paper_below_band_rel_change'] * 100:+.2f}%)")
    out += oracle_sentences(metrics)
    out += warnings(metrics)
    return "\n".join(out)
