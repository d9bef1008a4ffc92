"""What time a drive actually covers: the ranges with ego data and the holes between them (a
log salvaged with ``--recover`` can miss minutes in the middle), and whether a requested window
came out shorter. Reports state these so numbers over damaged data are not taken at face value."""

from __future__ import annotations

from typing import Any

import numpy as np

from replay.logs.format import MAX_EGO_GAP_S

WINDOW_TOL_S = 1.0  # a window this much shorter than asked for is "shortened"


def ranges_and_gaps(t: np.ndarray, max_gap_s: float = MAX_EGO_GAP_S) -> tuple[list[list[float]], list[list[float]]]:
    """([[start, end], ...] covered by ego samples, [[start, end], ...] of holes longer than
    ``max_gap_s``), in the times of ``t`` (s)."""
    t = np.asarray(t, float)
    if t.size == 0:
        return [], []
    cut = np.nonzero(np.diff(t) > max_gap_s)[0]
    starts = np.concatenate([[0], cut + 1])
    ends = np.concatenate([cut, [t.size - 1]])
    ranges = [[float(t[a]), float(t[b])] for a, b in zip(starts, ends)]
    gaps = [[float(t[i]), float(t[i + 1])] for i in cut]
    return ranges, gaps


def coverage(t: np.ndarray, requested: tuple[float | None, float | None], recovered: str | None) -> dict[str, Any]:
    """run.json's ``data``: ``recovered`` (the salvage note or None), ``salvaged_s`` and
    ``gaps_s`` (see `ranges_and_gaps`), ``requested_window_s`` and ``window_shortened`` (a
    sentence, or None when the window is what was asked for)."""
    ranges, gaps = ranges_and_gaps(t)
    start, end = requested
    short = None
    if len(t) and end is not None and float(t[-1]) < end - WINDOW_TOL_S:
        lo = f"{start:.1f}" if start is not None else f"{float(t[0]):.1f}"
        short = (f"the requested window {lo}-{end:.1f} s became {float(t[0]):.1f}-{float(t[-1]):.1f} s: "
                 "the log " + ("is damaged or cut off" if recovered else "ends") + " before its end")
    return {"recovered": recovered, "salvaged_s": ranges, "gaps_s": gaps,
            "requested_window_s": [start, end], "window_shortened": short}


def data_warnings(data: dict[str, Any] | None) -> list[str]:
    """The sentences a report shows for missing data (empty when nothing is missing)."""
    if not data:
        return []
    out = []
    gaps = data.get("gaps_s") or []
    if data.get("recovered") or gaps:
        ranges = ", ".join(f"{a:.1f}-{b:.1f} s" for a, b in data.get("salvaged_s") or [])
        holes = ", ".join(f"{a:.1f}-{b:.1f} s ({b - a:.1f} s)" for a, b in gaps)
        out.append("DATA MISSING: " + ("recovered log; " if data.get("recovered") else "")
                   + f"data covers {ranges}" + (f"; no data in {holes} (not counted for any driver: "
                                                "time, distance, energy, comfort or events)" if holes else ""))
    if data.get("window_shortened"):
        out.append(f"WINDOW SHORTENED: {data['window_shortened']}")
    return out
