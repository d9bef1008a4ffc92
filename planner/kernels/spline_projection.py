"""Projection of a few points on a window of the smoothed reference line (the un-hinted, tree-free
branch of `planner.reference_line.ReferenceLine.to_frenet`: the ego every cycle, static obstacles).

Line samples ``s``, ``x``, ``y`` (the window); the cubic spline of the whole route (knots ``gs``,
coefficients ``coef`` (K-1, 4, 2) for p(t) = c0 t^3 + c1 t^2 + c2 t + c3); evaluation is clamped
to [s0, s1] and continues straight along the end tangent beyond.

1. coarse: nearest chord of every ``coarse``-th sample (first chord open backwards, last forwards);
2. fine: the 3 * coarse segments from the chord before it (the window's first/last segment open
   when ``extend_first`` / ``extend_last``); chord parameter -> first guess of s;
3. Newton on f(s) = (q - c(s)) . c'(s) = 0 (steps clipped to one sample spacing, at most 3 steps,
   all points stop together once every step is below 1e-7 m); l from the unit tangent.

The numpy reference is that branch of `ReferenceLine._project` itself; the kernel does the same
float operations in the same order (bit-identical results, tests/test_kernels.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels


@kernels.jit
def _project_compiled(px, py, s, x, y, gs, coef, s0, s1, extend_first, extend_last,
                      coarse):  # pragma: no cover - compiled; checked against the reference
    m = px.shape[0]
    nseg = s.shape[0] - 1
    # Chord vertices: every coarse-th sample and the last one.
    nc = (nseg + coarse - 1) // coarse + 1
    cidx = np.empty(nc, np.int64)
    for i in range(nc - 1):
        cidx[i] = i * coarse
    cidx[nc - 1] = nseg
    sp = np.empty(m)
    span = 3 * coarse
    for q in range(m):
        qx, qy = px[q], py[q]
        best = np.inf
        kc = -1
        for i in range(nc - 1):
            ax, ay = x[cidx[i]], y[cidx[i]]
            ex, ey = x[cidx[i + 1]] - ax, y[cidx[i + 1]] - ay
            len2 = ex * ex + ey * ey
            rx, ry = qx - ax, qy - ay
            t = (rx * ex + ry * ey) / len2
            lo = -np.inf if i == 0 else 0.0
            hi = np.inf if i == nc - 2 else 1.0
            t = t if not t < lo else lo  # np.maximum / np.minimum (NaN propagates)
            t = t if not t > hi else hi
            dx, dy = rx - t * ex, ry - t * ey
            d2 = dx * dx + dy * dy
            if kc < 0 or d2 < best or (np.isnan(d2) and not np.isnan(best)):
                best, kc = d2, i
                if np.isnan(d2):
                    break
        first = cidx[kc - 1 if kc > 1 else 0]
        best = np.inf
        jb = -1
        tb = 0.0
        for j in range(span):
            sg = first + j if first + j < nseg - 1 else nseg - 1
            ax, ay = x[sg], y[sg]
            ex, ey = x[sg + 1] - ax, y[sg + 1] - ay
            len2 = ex * ex + ey * ey
            t = ((qx - ax) * ex + (qy - ay) * ey) / len2
            lo = -np.inf if (sg == 0 and extend_first) else 0.0
            hi = np.inf if (sg == nseg - 1 and extend_last) else 1.0
            t = t if not t < lo else lo
            t = t if not t > hi else hi
            dx, dy = qx - ax - t * ex, qy - ay - t * ey
            d2 = dx * dx + dy * dy
            if jb < 0 or d2 < best or (np.isnan(d2) and not np.isnan(best)):
                best, jb, tb = d2, sg, t
                if np.isnan(d2):
                    break
        sp[q] = s[jb] + tb * (s[jb + 1] - s[jb])
    ds_max = s[1] - s[0]
    cx = np.empty(m)
    cy = np.empty(m)
    d1x = np.empty(m)
    d1y = np.empty(m)
    ng = gs.shape[0]
    for it in range(4):
        smax = 0.0
        steps = np.empty(m)
        for q in range(m):
            sq = sp[q]
            sc = sq if not sq < s0 else s0
            sc = sc if not sc > s1 else s1
            i = np.searchsorted(gs, sc, side="right") - 1
            i = i if i > 0 else 0
            i = i if i < ng - 2 else ng - 2
            t = sc - gs[i]
            c0x, c0y = coef[i, 0, 0], coef[i, 0, 1]
            c1x, c1y = coef[i, 1, 0], coef[i, 1, 1]
            c2x, c2y = coef[i, 2, 0], coef[i, 2, 1]
            pxq = ((c0x * t + c1x) * t + c2x) * t + coef[i, 3, 0]
            pyq = ((c0y * t + c1y) * t + c2y) * t + coef[i, 3, 1]
            ax = (3 * c0x * t + 2 * c1x) * t + c2x
            ay = (3 * c0y * t + 2 * c1y) * t + c2y
            bx = 6 * c0x * t + 2 * c1x
            by = 6 * c0y * t + 2 * c1y
            if sq < s0 or sq > s1:
                nrm = np.hypot(ax, ay)
                ax, ay = ax / nrm, ay / nrm
                pxq, pyq = pxq + (sq - sc) * ax, pyq + (sq - sc) * ay
                bx, by = 0.0, 0.0
            cx[q], cy[q], d1x[q], d1y[q] = pxq, pyq, ax, ay
            rxs, rys = px[q] - pxq, py[q] - pyq
            f = rxs * ax + rys * ay
            fp = -(ax * ax + ay * ay) + rxs * bx + rys * by
            fp = fp if fp < -1e-9 else -1.0
            st = -f / fp
            st = st if not st < -ds_max else -ds_max
            st = st if not st > ds_max else ds_max
            steps[q] = st
            a = abs(st)
            if a > smax or np.isnan(a):
                smax = a
        if it == 3 or smax < 1e-7:
            break
        for q in range(m):
            sp[q] = sp[q] + steps[q]
    l = np.empty(m)
    for q in range(m):
        nrm = np.hypot(d1x[q], d1y[q])
        tx, ty = d1x[q] / nrm, d1y[q] / nrm
        l[q] = (px[q] - cx[q]) * (-ty) + (py[q] - cy[q]) * tx
    return sp, l


def project(px, py, s, x, y, gs, coef, s0, s1, extend_first, extend_last, coarse):
    """(s, l) of each point, compiled (the caller, `ReferenceLine._project`, holds the numpy
    reference and calls this only when `planner.kernels.enabled`); see the module docstring for
    the arguments. ``s``/``x``/``y`` need at least two samples."""
    return _project_compiled(np.ascontiguousarray(px, dtype=np.float64), np.ascontiguousarray(py, dtype=np.float64),
                             np.ascontiguousarray(s, dtype=np.float64), np.ascontiguousarray(x, dtype=np.float64),
                             np.ascontiguousarray(y, dtype=np.float64), gs, coef, float(s0), float(s1),
                             bool(extend_first), bool(extend_last), int(coarse))
