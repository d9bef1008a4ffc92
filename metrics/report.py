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
    ("Energy (Wh/km)", "energy.wh_per_km", _num(".1f"), True),
    ("Net battery energy (kWh)", "energy.net_kwh", _num(".3f"), True),
    ("Traction (kWh)", "energy.traction_kwh", _num(".3f"), False),
    ("Regen recovered (kWh)", "energy.regen_kwh", _num(".3f"), False),
    ("Friction-brake loss (kWh)", "energy.friction_kwh", _num(".3f"), False),
    ("Auxiliary (kWh)", "energy.aux_kwh", _num(".3f"), False),
    ("Proxy energy, integral of abs(a) v dt (J/kg)", "energy.proxy", _num(".0f"), False),
    ("Trip time (s)", "progress.duration_s", _num(".1f"), True),
    ("Distance (km)", "progress.distance_m", _num(".3f", 1e-3), False),
    ("Mean speed (km/h)", "progress.mean_speed_mps", _num(".1f", 3.6), False),
    ("Decel time below regen band (%)", "regen_band.below", _num(".1f", 100), True),
    ("Decel time in regen band (%)", "regen_band.inside", _num(".1f", 100), False),
    ("Decel time above regen band (%)", "regen_band.above", _num(".1f", 100), False),
    ("Min gap (m)", "safety.min_gap_m", _num(".1f"), True),
    ("Min TTC (s)", "safety.min_ttc_s", _num(".1f"), False),
    ("Collisions caused by the ego", "safety.collisions", _num(".0f"), True),
    ("Contacts by recorded traffic (non-reactive replay)", "safety.contacts_by_recorded_traffic", _num(".0f"), True),
    ("Red-signal violations", "safety.red_violations", _num(".0f"), True),
    ("Max abs jerk (m/s^3)", "comfort.max_abs_jerk", _num(".2f"), True),
    ("RMS jerk (m/s^3)", "comfort.rms_jerk", _num(".2f"), False),
    ("Max accel (m/s^2)", "comfort.max_accel", _num(".2f"), False),
    ("Max decel (m/s^2)", "comfort.max_decel", _num(".2f"), False),
    ("Completed", "progress.completed", _num(""), False),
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


def comparison_rows(metrics: dict[str, Any], terminal: bool = False) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the comparison table; the last column is EHMPP minus baseline."""
    drv = [d for d in DRIVERS if d in metrics["drivers"]]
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


def plain_summary(metrics: dict[str, Any]) -> list[str]:
    """Sentences describing the trade-off, generated from the numbers."""
    D = metrics["drivers"]
    out: list[str] = []
    if "ehmpp" in D and "baseline" in D:
        e, b = D["ehmpp"], D["baseline"]
        ne, nb = e["energy"]["net_kwh"], b["energy"]["net_kwh"]
        we, wb = e["energy"]["wh_per_km"], b["energy"]["wh_per_km"]
        te, tb = e["progress"]["duration_s"], b["progress"]["duration_s"]
        if ne is not None and nb:
            rel = (ne - nb) / abs(nb)
            more_less = "less" if rel < 0 else "more"
            s = f"EHMPP used {_pct(rel)} {more_less} net battery energy than the baseline ({ne:.3f} vs {nb:.3f} kWh"
            if we is not None and wb:
                s += f"; {we:.1f} vs {wb:.1f} Wh/km, {(we - wb) / wb * 100:+.1f}% per km"
            s += ")"
            dt = te - tb
            if abs(dt) < 0.05:
                s += " in the same trip time."
            else:
                s += f" and took {abs(dt):.1f} s {'longer' if dt > 0 else 'less'} ({te:.1f} vs {tb:.1f} s)."
            out.append(s)
        be, bb = e["regen_band"]["below"], b["regen_band"]["below"]
        if be is not None and bb is not None:
            s = (f"Share of deceleration time below the regen band (regen cannot engage): EHMPP "
                 f"{be * 100:.1f}% vs baseline {bb * 100:.1f}%")
            if bb > 0:
                s += f", a relative change of {(be - bb) / bb * 100:+.1f}% (the paper reports -11.74%)"
            out.append(s + ".")
        sd = metrics["comparison"].get("same_distance") or {}
        if sd.get("distance_m") and sd["net_kwh"].get("ehmpp") is not None and sd["net_kwh"].get("baseline"):
            se, sb = sd["net_kwh"]["ehmpp"], sd["net_kwh"]["baseline"]
            out.append(f"Over the {sd['distance_m'] / 1e3:.2f} km every driver covered: EHMPP {se:.3f} kWh vs "
                       f"baseline {sb:.3f} kWh ({(se - sb) / abs(sb) * 100:+.1f}%), in "
                       f"{sd['time_s']['ehmpp']:.0f} vs {sd['time_s']['baseline']:.0f} s.")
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
        wl, we = D["logged"]["energy"]["wh_per_km"], D["ehmpp"]["energy"]["wh_per_km"]
        if wl and we is not None:
            out.append(f"Against the recorded driver ({wl:.1f} Wh/km), EHMPP's energy per km is "
                       f"{(we - wl) / wl * 100:+.1f}%.")
    out += oracle_sentences(metrics)
    if metrics.get("mode") == "open-loop":
        out.append("Open-loop mode: the planners did not drive; energy and progress are the recorded "
                   "path's, see the open-loop errors.")
    return out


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


def render_markdown(metrics: dict[str, Any], run_info: dict[str, Any], figures: list[str]) -> str:
    """report.md."""
    header, rows = comparison_rows(metrics)
    veh = metrics.get("vehicle")
    win = run_info.get("window_s")
    lines = [f"# EHMPP replay report: {run_info.get('log_name', metrics.get('log'))}", "",
             f"Log `{metrics.get('log')}`, vehicle `{veh}`, mode {metrics.get('mode')}, "
             + (f"drive time {win[0]:.1f}-{win[1]:.1f} s, " if win else "")
             + f"route {run_info.get('route_length_m', 0) / 1e3:.2f} km, dt {run_info.get('dt')} s.", "",
             "## Summary", ""]
    lines += [f"- {s}" for s in plain_summary(metrics)]
    lines += ["", "## Comparison", "", markdown_table(header, rows), "",
              "Deceleration time = steps with a < -0.05 m/s^2; the regen band is the vehicle's "
              f"{_get(next(iter(metrics['drivers'].values())), 'regen_band.band_mps2')} m/s^2. "
              "Energy: planner.energy model on the executed speed trace.", ""]
    ol = _open_loop_md(metrics)
    if ol:
        lines.append(ol)
    lines += ["## Figures", ""]
    for f in figures:
        lines += [f"![{FIG_TITLES.get(f, f)}]({f})", ""]
    return "\n".join(lines) + "\n"


def render_html(metrics: dict[str, Any], run_info: dict[str, Any], figures: list[str],
                base: Path | None) -> str:
    """Self-contained report.html (figures embedded as base64 PNG, no external resources)."""
    header, rows = comparison_rows(metrics)
    esc = html.escape
    th = "".join(f"<th>{esc(h)}</th>" for h in header)
    trs = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in rows)
    summ = "".join(f"<li>{esc(s)}</li>" for s in plain_summary(metrics))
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
            f"<h1>{title}</h1><p>Log {esc(str(metrics.get('log')))}, vehicle {esc(str(metrics.get('vehicle')))}, "
            f"mode {esc(str(metrics.get('mode')))}.</p><h2>Summary</h2><ul>{summ}</ul>"
            f"<h2>Comparison</h2><table><tr>{th}</tr>{trs}</table><h2>Figures</h2>{''.join(imgs)}"
            "</body></html>\n")


def render(metrics: dict[str, Any], run_info: dict[str, Any], figures: list[str], fmt: str,
           base: Path | None = None) -> str:
    """The report in ``fmt`` (md | json | html)."""
    if fmt == "md":
        return render_markdown(metrics, run_info, figures)
    if fmt == "html":
        return render_html(metrics, run_info, figures, base)
    if fmt == "json":
        header, rows = comparison_rows(metrics)
        return json.dumps({"summary": plain_summary(metrics), "table": {"header": header, "rows": rows},
                           "figures": figures, "metrics": metrics}, indent=2, allow_nan=False) + "\n"
    raise ValueError(fmt)


def terminal_report(metrics: dict[str, Any]) -> str:
    """The short comparison printed at the end of `ehmpp replay`."""
    header, rows = comparison_rows(metrics, terminal=True)
    head = metrics["comparison"].get("headline", {})
    out = [f"{metrics.get('log')}", text_table(header, rows)]
    if head.get("below_band_rel_change") is not None:
        out.append(f"headline: below-band deceleration share {head['below_band_rel_change'] * 100:+.1f}% "
                   f"EHMPP vs baseline (paper: {head['paper_below_band_rel_change'] * 100:+.2f}%)")
    out += oracle_sentences(metrics)
    return "\n".join(out)
