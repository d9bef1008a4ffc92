"""pareto.png of a cruise-speed sweep: energy per km against trip time, one curve per planner.

Each planner's completed runs are points labelled with their cruise setting; its non-dominated
points are joined by a line (the trade-off curve); its default setting is a star; runs that did
not reach the destination are listed in the legend only (their trip time is not comparable).
The recorded driver is one point. ``extra_curves`` adds other curves (e.g. an oracle's frontier):
each ``{"label": str, "trip_time_s": [...], "wh_per_km": [...]}``, drawn as a line with markers.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from metrics.figures import COLORS  # noqa: E402
from metrics.pareto import non_dominated  # noqa: E402

ENERGY = "wh_per_km_normalised"


def pareto_figure(sweep: dict[str, Any], extra_curves: list[dict[str, Any]] | None = None) -> Any:
    """The matplotlib figure of ``sweep`` (the sweep.json dict) with optional extra curves."""
    fig, ax = plt.subplots(figsize=(8, 5))
    runs = sweep.get("runs", [])
    for p in dict.fromkeys(r["planner"] for r in runs):
        done = [r for r in runs if r["planner"] == p and r["completed"] and r.get(ENERGY) is not None]
        short = [r for r in runs if r["planner"] == p and not r["completed"]]
        color = COLORS.get(p)
        if done:
            idx = non_dominated([r["trip_time_s"] for r in done], [r[ENERGY] for r in done])
            front = [done[i] for i in idx]
            ax.plot([r["trip_time_s"] for r in front], [r[ENERGY] for r in front], "-", color=color, lw=1.6,
                    label=f"{p} (non-dominated)")
            ax.scatter([r["trip_time_s"] for r in done], [r[ENERGY] for r in done], color=color, s=22, zorder=3)
            for r in done:
                ax.annotate(r["cruise"], (r["trip_time_s"], r[ENERGY]), textcoords="offset points",
                            xytext=(4, 4), fontsize=7, color=color)
            for r in done:
                if r.get("default"):
                    ax.scatter([r["trip_time_s"]], [r[ENERGY]], marker="*", s=180, color=color,
                               edgecolor="black", zorder=4, label=f"{p} default ({r['cruise']})")
        if short:
            ax.plot([], [], " ", label=f"{p}: {', '.join(r['cruise'] for r in short)} did not reach the destination")
    lg = sweep.get("logged")
    if lg and lg.get("trip_time_s") is not None and lg.get(ENERGY) is not None:
        ax.scatter([lg["trip_time_s"]], [lg[ENERGY]], marker="D", s=60, color=COLORS.get("logged"),
                   edgecolor="black", zorder=4, label="recorded driver")
    for c in extra_curves or []:
        ax.plot(c["trip_time_s"], c["wh_per_km"], "o--", lw=1.4, ms=4, label=c["label"], color=c.get("color"))
    tm = sweep.get("time_matched") or {}
    if tm.get("trip_time_s") is not None:
        ax.axvline(tm["trip_time_s"], color="grey", lw=0.8, ls=":", label="baseline default trip time")
    ax.set_xlabel("trip time to the destination (s)")
    ax.set_ylabel("net battery energy, end-state normalised (Wh/km)")
    ax.set_title(f"Energy against trip time: {sweep.get('log_name')}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def write_pareto_figure(sweep: dict[str, Any], path: str | Path,
                        extra_curves: list[dict[str, Any]] | None = None) -> Path:
    """Write pareto.png at ``path`` (temp file then rename); returns the path."""
    path = Path(path)
    fig = pareto_figure(sweep, extra_curves)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        fig.savefig(tmp, dpi=110, format="png", metadata={"Software": None})
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)
    return path
