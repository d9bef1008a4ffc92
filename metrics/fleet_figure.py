"""The fleet summary's figure: the distribution of per-log savings (matplotlib, offline PNG)."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from metrics.fleet import QUANTITIES, SCORING, describe  # noqa: E402

FIGURE = "fig_fleet_savings.png"
SHOWN = ("energy_saving_pct", "same_distance_saving_pct", "same_distance_trip_delta_s", "trip_time_delta_s",
         *(f"{m}_normalised_saving_pct" for m in SCORING),  # the saving under each scoring model
         "ehmpp_gap_closed_pct", "ehmpp_spat_gap_closed_pct", "spat_trip_time_pct")  # those some log has
# row fields drawn that are not a summarised quantity of their own (the trip time beside one)
EXTRA_LABELS = {"same_distance_trip_delta_s": ("Time to the distance both covered, EHMPP minus baseline", "s")}
TITLE_WIDTH = 44  # characters per title line: three panels to a row must not run into each other


def _values(summary: dict[str, Any], key: str) -> list[float]:
    return [float(r[key]) for r in summary["logs"] if r.get(key) is not None]


def shown(summary: dict[str, Any]) -> list[str]:
    """The quantities the figure draws: those some log has, except a trip-time difference that
    is zero on every log (closed loop over a fixed window: every driver's duration is the
    window's; the time to the distance both covered is drawn instead)."""
    out = []
    for k in SHOWN:
        vals = _values(summary, k)
        if not vals or (k.endswith("_delta_s") and all(abs(v) < 1e-9 for v in vals)):
            continue
        out.append(k)
    return out


def write_fleet_figure(summary: dict[str, Any], path: str | Path) -> Path:
    """Per-log savings (dots, one per log) with the fleet mean and its bootstrap 95 % interval,
    next to the trip-time difference, and with ``--oracle`` and ``ehmpp_spat`` the gap to the
    oracle each EHMPP closes and SPaT's trip time against EHMPP (the panels of `shown`, which
    must not be empty; three to a row)."""
    labels = {**{k: (label, unit) for k, label, unit in QUANTITIES}, **EXTRA_LABELS}
    keys = shown(summary)
    if not keys:
        raise ValueError("no log has a saving to draw")
    ncol = min(3, len(keys))
    nrow = -(-len(keys) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.6 * nrow), squeeze=False)
    for ax in axes.flat[len(keys):]:
        ax.set_visible(False)
    rng = np.random.default_rng(0)  # jitter only (fixed: same fleet, same picture)
    for ax, key in zip(axes.flat, keys):
        vals = np.array(_values(summary, key), float)
        q = summary["fleet"].get(key) or describe(list(vals))
        x = rng.uniform(-0.12, 0.12, vals.size)
        ax.scatter(x, vals, s=18, alpha=0.7, color="#1b9e77", label="per log")
        if len(vals) >= 5:
            ax.violinplot(vals, positions=[0.45], widths=0.4, showextrema=False)
        ax.axhline(0.0, color="grey", lw=0.8)
        if q["ci95"]:
            ax.errorbar([0.0], [q["mean"]], yerr=[[q["mean"] - q["ci95"][0]], [q["ci95"][1] - q["mean"]]],
                        fmt="o", color="black", capsize=6, label="mean, 95% CI")
        elif q["mean"] is not None:
            ax.plot([0.0], [q["mean"]], "o", color="black", label="mean")
        label, unit = labels[key]
        ax.set_title(textwrap.fill(label, TITLE_WIDTH), fontsize=9)
        ax.set_ylabel(unit)
        ax.set_xticks([])
        ax.set_xlim(-0.4, 0.8)
        ax.legend(fontsize=7, loc="best")
    n = summary["counts"]["replayed"]
    fig.suptitle(f"EHMPP vs baseline over {n} logs (positive saving = EHMPP used less)", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110, format="png", metadata={"Software": None})
    plt.close(fig)
    return path
