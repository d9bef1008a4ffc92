"""Report figures, rendered offline with matplotlib's Agg backend (PNG files, no browser/CDN).

* ``fig_accel_histogram.png``: time share per acceleration bin of the three drivers overlaid,
  regen band shaded (the paper's Fig. 6);
* ``fig_power_energy.png``: battery power and cumulative net battery energy against distance
  (the paper's Fig. 7, "same distance");
* ``fig_speed.png``: speed against time and against distance (with the route's speed limit).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import polars as pl  # noqa: E402

from metrics.energy import cumulative_energy  # noqa: E402
from planner.vehicle import Vehicle  # noqa: E402

COLORS = {"ehmpp": "#1b9e77", "ehmpp_spat": "#9467bd", "baseline": "#d95f02", "logged": "#8c8c8c", "oracle": "#222222"}  # logged grey as in the recording
FIGURES = ("fig_accel_histogram.png", "fig_power_energy.png", "fig_speed.png")


def _drivers(metrics: dict[str, Any]) -> list[str]:
    return list(metrics.get("drivers", {}))


def _save(fig: Any, path: Path, atomic: bool) -> None:
    if atomic:
        tmp = path.with_name(f".{path.name}.tmp")
        fig.savefig(tmp, dpi=110, format="png", metadata={"Software": None})
        os.replace(tmp, path)
    else:
        fig.savefig(path, dpi=110, format="png", metadata={"Software": None})
    plt.close(fig)


def accel_histogram_figure(metrics: dict[str, Any]) -> Any:
    """Fig. 6: acceleration time shares per bin, drivers overlaid."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for d in _drivers(metrics):
        h = metrics["drivers"][d]["accel_histogram"]
        e = np.asarray(h["edges"])
        ax.stairs(np.asarray(h["shares"]) * 100, e, label=d, color=COLORS.get(d), lw=1.6)
    band = next(iter(metrics["drivers"].values()))["regen_band"].get("band_mps2", [0.5, 3.0])
    ax.axvspan(-band[1], -band[0], color="0.9", zorder=0, label="regen band")
    ax.set_xlabel("acceleration (m/s$^2$)")
    ax.set_ylabel("share of time (%)")
    ax.set_title("Acceleration distribution")
    ax.legend()
    fig.tight_layout()
    return fig


def power_energy_figure(table: pl.DataFrame, vehicle: Vehicle, drivers: list[str]) -> Any:
    """Fig. 7: battery power and cumulative net energy against distance."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for d in drivers:
        part = table.filter(pl.col("driver") == d).sort("tick")
        if part.height < 2:
            continue
        dist, e = cumulative_energy(part, vehicle)
        p_kw = part["battery_w"].to_numpy() / 1e3
        ax1.plot(dist / 1e3, p_kw, lw=0.6, color=COLORS.get(d), label=d)
        ax2.plot(dist / 1e3, e, lw=1.4, color=COLORS.get(d), label=d)
    ax1.set_ylabel("battery power (kW)")
    ax1.axhline(0, color="0.5", lw=0.5)
    ax2.set_ylabel("cumulative net energy (kWh)")
    ax2.set_xlabel("distance (km)")
    ax1.legend(loc="upper right")
    ax1.set_title("Power and energy against distance")
    fig.tight_layout()
    return fig


def speed_figure(table: pl.DataFrame, drivers: list[str], run_info: dict[str, Any]) -> Any:
    """Speed against time and against route station."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6))
    for d in drivers:
        part = table.filter(pl.col("driver") == d).sort("tick")
        ax1.plot(part["t"].to_numpy(), part["v"].to_numpy() * 3.6, lw=0.8, color=COLORS.get(d), label=d)
        ax2.plot(part["s"].to_numpy() / 1e3, part["v"].to_numpy() * 3.6, lw=0.8, color=COLORS.get(d), label=d)
    ax1.set_xlabel("time (s)")
    ax2.set_xlabel("route station (km)")
    for ax in (ax1, ax2):
        ax.set_ylabel("speed (km/h)")
    ax1.legend(loc="upper right")
    ax1.set_title("Speed profiles")
    fig.tight_layout()
    return fig


def write_figures(table: pl.DataFrame, metrics: dict[str, Any], vehicle: Vehicle,
                  run_info: dict[str, Any], folder: Path, *, atomic: bool = False) -> list[str]:
    """Render the figures into ``folder``; returns their file names."""
    folder = Path(folder)
    drivers = _drivers(metrics)
    _save(accel_histogram_figure(metrics), folder / FIGURES[0], atomic)
    _save(power_energy_figure(table, vehicle, drivers), folder / FIGURES[1], atomic)
    _save(speed_figure(table, drivers, run_info), folder / FIGURES[2], atomic)
    return list(FIGURES)
