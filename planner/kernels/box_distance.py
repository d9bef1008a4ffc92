"""Footprint distance from one box placed at many poses (the ego at the path points) to one fixed
box (a parked car), for the clearance speed caps (`planner.clearance.pass_speed_caps`).

The reference is `planner.footprint.box_distance` itself (the one geometry behind every safety
number): corners, corner-to-edge distances both ways, and the separating-axis overlap test,
vectorised in numpy over the poses (~60 numpy calls and (m, 4, 4, 2) temporaries per obstacle,
~0.3 ms for a long pass). The compiled loop does the same float operations per pose in the same
order. The angles' cosines and sines are computed by numpy first and passed in, exactly as the
reference evaluates them (over the poses' array; the fixed box's as a scalar), because libm's
and numpy's vectorised cos/sin can differ in the last bit: so the results are bit-identical
(tests/test_kernels.py).
"""

from __future__ import annotations

import numpy as np

from planner import footprint, kernels

__all__ = ["box_distance_to_one"]


@kernels.jit
def _distance_compiled(ax, ay, ca, sa, al, aw, bx, by, cb, sb, bl, bw, sg):  # pragma: no cover - compiled
    m = ax.shape[0]
    out = np.empty(m)
    pa = np.empty((4, 2))
    pb = np.empty((4, 2))
    ha_l, ha_w, hb_l, hb_w = al / 2, aw / 2, bl / 2, bw / 2
    for k in range(4):  # the fixed box's corners (box_corners: x + u c - w s, y + u s + w c)
        u = 0.5 * bl * sg[k, 0]
        w = 0.5 * bw * sg[k, 1]
        pb[k, 0] = bx + u * cb - w * sb
        pb[k, 1] = by + u * sb + w * cb
    for i in range(m):
        for k in range(4):
            u = 0.5 * al * sg[k, 0]
            w = 0.5 * aw * sg[k, 1]
            pa[k, 0] = ax[i] + u * ca[i] - w * sa[i]
            pa[k, 1] = ay[i] + u * sa[i] + w * ca[i]
        # least corner-to-edge distance, both ways (footprint._corner_to_edges), then np.minimum
        dmin = np.empty(2)
        for way in range(2):
            best = np.inf
            for j in range(4):
                jn = (j + 1) % 4
                if way == 0:
                    qx, qy, abx, aby = pb[j, 0], pb[j, 1], pb[jn, 0] - pb[j, 0], pb[jn, 1] - pb[j, 1]
                else:
                    qx, qy, abx, aby = pa[j, 0], pa[j, 1], pa[jn, 0] - pa[j, 0], pa[jn, 1] - pa[j, 1]
                den = max(abx * abx + aby * aby, 1e-12)
                for c in range(4):
                    if way == 0:
                        px, py = pa[c, 0], pa[c, 1]
                    else:
                        px, py = pb[c, 0], pb[c, 1]
                    t = ((px - qx) * abx + (py - qy) * aby) / den
                    t = min(max(t, 0.0), 1.0)
                    ex = px - (qx + t * abx)
                    ey = py - (qy + t * aby)
                    d = np.sqrt(ex * ex + ey * ey)
                    if d < best or np.isnan(d):
                        best = d
            dmin[way] = best
        d = dmin[0] if (dmin[0] < dmin[1] or np.isnan(dmin[0])) else dmin[1]
        # separating-axis overlap (footprint.boxes_overlap), its operations in its order
        dx = bx - ax[i]
        dy = by - ay[i]
        c_a, s_a = ca[i], sa[i]
        overlap = True
        for axis in range(4):
            if axis == 0:
                nx, ny = c_a, s_a
            elif axis == 1:
                nx, ny = -s_a, c_a
            elif axis == 2:
                nx, ny = cb, sb
            else:
                nx, ny = -sb, cb
            dist = abs(dx * nx + dy * ny)
            ra = ha_l * abs(c_a * nx + s_a * ny) + ha_w * abs(-s_a * nx + c_a * ny)
            rb = hb_l * abs(cb * nx + sb * ny) + hb_w * abs(-sb * nx + cb * ny)
            overlap = overlap and (dist <= ra + rb)
        out[i] = 0.0 if overlap else d
    return out


def box_distance_to_one(ax: np.ndarray, ay: np.ndarray, ayaw: np.ndarray, al: float, aw: float, bx: float,
                        by: float, byaw: float, bl: float, bw: float) -> np.ndarray:
    """`planner.footprint.box_distance` of boxes (ax, ay, ayaw) (m,) of size (al, aw) to the one
    box (bx, by, byaw, bl, bw); compiled when `planner.kernels.enabled`, else the reference."""
    if not kernels.enabled():
        return footprint.box_distance(ax, ay, ayaw, al, aw, bx, by, byaw, bl, bw)
    ax, ay, ayaw = (np.ascontiguousarray(a, dtype=np.float64) for a in (ax, ay, ayaw))
    ca, sa = np.cos(ayaw), np.sin(ayaw)
    byaw = np.asarray(byaw, float)  # a 0-d angle: numpy's cos/sin of it, as the reference's
    cb, sb = float(np.cos(byaw)), float(np.sin(byaw))
    return _distance_compiled(ax, ay, ca, sa, float(al), float(aw), float(bx), float(by), cb, sb,
                              float(bl), float(bw), footprint.CORNER_SIGNS)
