"""Points onto a route: arc length and lateral offset of world positions, following a driven
path, and the route's heading. Used by the replay engines and the results table (`replay.sim`)
and by log tools such as the scenario variants (`replay.logs.variants`)."""

from __future__ import annotations

import numpy as np

from planner.route import Route


def route_heading(route: Route, s: np.ndarray) -> np.ndarray:
    """Heading (rad) of the route polyline segment at arc length ``s``."""
    pts = route.centerline
    seg = np.diff(pts, axis=0)
    idx = np.clip(np.searchsorted(route.s, s, side="right") - 1, 0, len(seg) - 1)
    return np.arctan2(seg[idx, 1], seg[idx, 0])


def project_windowed(route: Route, x: np.ndarray, y: np.ndarray, s_lo: np.ndarray,
                     s_hi: np.ndarray, chunk: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """Project points onto the route, each searching only the segments overlapping
    ``[s_lo, s_hi]`` (keeps the right branch of a self-approaching route). Returns (s, l), l
    positive to the left. Vectorised in chunks."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    n = x.size
    s_out = np.empty(n)
    l_out = np.empty(n)
    pts = route.centerline
    rs = route.s
    nseg = len(pts) - 1
    p0 = pts[:-1]
    d = np.diff(pts, axis=0)
    seg_len = np.hypot(d[:, 0], d[:, 1])
    seg_len2 = np.where(seg_len > 0, seg_len ** 2, 1.0)
    i_lo_all = np.clip(np.searchsorted(rs, s_lo, side="right") - 1, 0, nseg - 1)
    i_hi_all = np.clip(np.searchsorted(rs, s_hi, side="left"), 0, nseg - 1)
    for c0 in range(0, n, chunk):
        sl = slice(c0, min(n, c0 + chunk))
        i_lo = i_lo_all[sl]
        width = int(np.max(i_hi_all[sl] - i_lo)) + 1 if i_lo.size else 1
        idx = i_lo[:, None] + np.arange(width)[None, :]
        valid = idx <= i_hi_all[sl][:, None]
        idx = np.minimum(idx, nseg - 1)
        px = x[sl, None] - p0[idx, 0]
        py = y[sl, None] - p0[idx, 1]
        u = np.clip((px * d[idx, 0] + py * d[idx, 1]) / seg_len2[idx], 0.0, 1.0)
        ex = px - u * d[idx, 0]
        ey = py - u * d[idx, 1]
        dist2 = np.where(valid, ex * ex + ey * ey, np.inf)
        j = np.argmin(dist2, axis=1)
        r = np.arange(idx.shape[0])
        k = idx[r, j]
        uu = u[r, j]
        s_out[sl] = rs[k] + uu * seg_len[k]
        cross = d[k, 0] * py[r, j] - d[k, 1] * px[r, j]
        l_out[sl] = np.sign(cross) * np.sqrt(dist2[r, j])
    return s_out, l_out


def project_path(route: Route, x: np.ndarray, y: np.ndarray, s0: float | None = None,
                 chunk: int = 50, slack_m: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """Project a driven path (consecutive samples) onto the route, following it from ``s0``
    (default: global nearest of the first sample) chunk by chunk so a loop can't make it jump."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    n = x.size
    s = np.empty(n)
    l = np.empty(n)
    if n == 0:
        return s, l
    if s0 is None:
        s0 = float(project_windowed(route, x[:1], y[:1], np.array([0.0]),
                                    np.array([route.length_m]))[0][0])
    hint = s0
    for c0 in range(0, n, chunk):
        sl = slice(c0, min(n, c0 + chunk))
        # the chunk's travel bounds how far ahead it can be
        step = np.hypot(np.diff(x[sl], prepend=x[sl][0]), np.diff(y[sl], prepend=y[sl][0]))
        reach = float(np.sum(step)) + slack_m
        m = sl.stop - sl.start
        ss, ll = project_windowed(route, x[sl], y[sl], np.full(m, hint - slack_m),
                                  np.full(m, hint + reach))
        s[sl], l[sl] = ss, ll
        hint = float(ss[-1])
    return s, l
