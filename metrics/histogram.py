"""Acceleration histogram per driver (the paper's Fig. 6): counts and time shares per bin.

Each row counts once in ``counts`` and its step duration ``w`` (see `metrics.energy.with_steps`)
in ``time_s``; ``shares`` = time_s / total time. Bins are ``[edges[i], edges[i+1])``, the last one
closed; accelerations outside the range are counted in ``below_range``/``above_range``, not
folded into the end bins.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

from metrics.energy import by_driver, with_steps

DEFAULT_LO, DEFAULT_HI, DEFAULT_WIDTH = -5.0, 3.0, 0.25


def default_edges(lo: float = DEFAULT_LO, hi: float = DEFAULT_HI,
                  width: float = DEFAULT_WIDTH) -> list[float]:
    """Bin edges from ``lo`` to ``hi`` every ``width`` m/s^2."""
    n = int(round((hi - lo) / width))
    return [float(x) for x in np.round(lo + width * np.arange(n + 1), 10)]


def accel_histogram(steps: pl.DataFrame, edges: list[float] | None = None) -> dict[str, dict[str, Any]]:
    """Per driver: ``{edges, counts, time_s, shares, below_range, above_range}``."""
    edges = default_edges() if edges is None else [float(e) for e in edges]
    e = np.asarray(edges)
    nb = e.size - 1
    lo, hi = float(e[0]), float(e[-1])
    a = pl.col("a")
    # searchsorted via polars: bin = number of inner edges <= a (uniform or not)
    idx = pl.lit(0, pl.Int32)
    for edge in e[1:-1]:
        idx = idx + (a >= float(edge)).cast(pl.Int32)
    b = (pl.when(a < lo).then(-1).when(a > hi).then(nb).otherwise(idx)).alias("bin")
    steps = with_steps(steps)
    grouped = (steps.select("_d", "w", b)
               .group_by("_d", "bin").agg(pl.len().alias("n"), pl.col("w").sum().alias("ts")))
    names = [r["driver"] for r in by_driver(steps, [])]
    out: dict[str, dict[str, Any]] = {}
    for drv in names:
        out[drv] = {"edges": edges, "counts": [0] * nb, "time_s": [0.0] * nb,
                    "below_range": 0, "above_range": 0}
    for di, bi, n, ts in grouped.sort("_d", "bin").iter_rows():
        d = out[names[di]]
        if bi < 0:
            d["below_range"] += int(n)
        elif bi >= nb:
            d["above_range"] += int(n)
        else:
            d["counts"][bi] += int(n)
            d["time_s"][bi] += float(ts)
    for d in out.values():
        tot = sum(d["time_s"])
        d["shares"] = [x / tot if tot > 0 else 0.0 for x in d["time_s"]]
    return out
