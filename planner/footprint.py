"""Footprint geometry: oriented boxes (centre, yaw, length along yaw, width), vectorised over pairs.

One geometry for every safety number: the replay's collision test, gap, clearance and time to
collision (`replay.sim.results`) and the planners' clearance rule (`planner.clearance`) all use
these functions, so a gap can never say "overlap" where the collision test says "no contact".

* `boxes_overlap`: separating-axis test (touching counts as overlap);
* `box_distance`: the Euclidean distance between the two footprints (0 when they overlap): the
  least distance from a corner of one box to an edge of the other, both ways (exact for convex
  polygons that do not intersect).
"""

from __future__ import annotations

import numpy as np

CORNER_SIGNS = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0]])  # FL, FR, RR, RL: (+-l/2, +-w/2)


def boxes_overlap(ax: np.ndarray, ay: np.ndarray, ayaw: np.ndarray, al: np.ndarray,
                  aw: np.ndarray, bx: np.ndarray, by: np.ndarray, byaw: np.ndarray,
                  bl: np.ndarray, bw: np.ndarray) -> np.ndarray:
    """Oriented-box overlap by the separating-axis theorem, vectorised over pairs.

    Boxes are given by centre, yaw, length (along yaw) and width. Touching counts as overlap.
    """
    dx = bx - ax
    dy = by - ay
    ca, sa = np.cos(ayaw), np.sin(ayaw)
    cb, sb = np.cos(byaw), np.sin(byaw)
    ha_l, ha_w, hb_l, hb_w = al / 2, aw / 2, bl / 2, bw / 2
    overlap = np.ones(np.broadcast(dx, dy).shape, dtype=bool)
    # candidate axes: both boxes' longitudinal and lateral unit vectors
    for nx, ny in ((ca, sa), (-sa, ca), (cb, sb), (-sb, cb)):
        dist = np.abs(dx * nx + dy * ny)
        ra = ha_l * np.abs(ca * nx + sa * ny) + ha_w * np.abs(-sa * nx + ca * ny)
        rb = hb_l * np.abs(cb * nx + sb * ny) + hb_w * np.abs(-sb * nx + cb * ny)
        overlap &= dist <= ra + rb
    return overlap


def box_corners(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, length: np.ndarray,
                width: np.ndarray) -> np.ndarray:
    """Corners (..., 4, 2) of boxes, ordered front-left, front-right, rear-right, rear-left."""
    x, y, yaw, length, width = np.broadcast_arrays(*(np.asarray(a, float) for a in (x, y, yaw, length, width)))
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    u = 0.5 * length[..., None] * CORNER_SIGNS[:, 0]
    w = 0.5 * width[..., None] * CORNER_SIGNS[:, 1]
    return np.stack([x[..., None] + u * c - w * s, y[..., None] + u * s + w * c], axis=-1)


def _corner_to_edges(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Least distance from the 4 corners of ``p`` (..., 4, 2) to the 4 edges of ``q`` (..., 4, 2)."""
    a = q[..., None, :, :]  # (..., 1, 4 edges, 2): edge starts
    b = np.roll(q, -1, axis=-2)[..., None, :, :]  # edge ends
    pt = p[..., :, None, :]  # (..., 4 corners, 1, 2)
    ab = b - a
    den = np.maximum((ab * ab).sum(-1), 1e-12)
    u = np.clip(((pt - a) * ab).sum(-1) / den, 0.0, 1.0)
    foot = a + u[..., None] * ab
    return np.sqrt(((pt - foot) ** 2).sum(-1)).min(axis=(-1, -2))


def box_distance(ax: np.ndarray, ay: np.ndarray, ayaw: np.ndarray, al: np.ndarray, aw: np.ndarray,
                 bx: np.ndarray, by: np.ndarray, byaw: np.ndarray, bl: np.ndarray,
                 bw: np.ndarray) -> np.ndarray:
    """Footprint-to-footprint distance of box pairs (m), 0 where they overlap (`boxes_overlap`)."""
    pa = box_corners(ax, ay, ayaw, al, aw)
    pb = box_corners(bx, by, byaw, bl, bw)
    pa, pb = np.broadcast_arrays(pa, pb)
    d = np.minimum(_corner_to_edges(pa, pb), _corner_to_edges(pb, pa))
    return np.where(boxes_overlap(ax, ay, ayaw, al, aw, bx, by, byaw, bl, bw), 0.0, d)
