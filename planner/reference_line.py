"""Smoothed reference line along a route, with vectorised Cartesian <-> Frenet projection.

The whole route centerline is resampled every ``ds`` metres of ROUTE arc length and smoothed once
(:meth:`ReferenceLine.for_route`, cached per Route object); each planning cycle takes a cheap window
view around the ego (:meth:`ReferenceLine.around`). The parameter ``s`` of the reference line is
the route's own arc length of the sample each smoothed point came from, so stop lines (``s_m``),
speed limits and grades stay valid in Frenet coordinates. The smoothed curve's own arc length
differs from ``s`` by the smoothing's tangential shift (``stretch`` reports max |d(arc)/ds - 1|,
~1 % at most on sample-like routes); the path conversions divide l' and l'' by d(arc)/ds (and
d(arc)/ds^2) so headings and curvatures stay exact to first order.

Smoothing: per coordinate, minimise  sum_i w_i |p_i - c_i|^2 + lam sum |D3 p|^2  (D3 the third
difference: a curvature-CHANGE penalty, whose null space holds straight lines and (locally)
circles, so arcs keep their radius). The deviation is then capped: samples that moved more than
``max_deviation_m`` get a larger w_i and the banded system is solved again (a few rounds).
Geometry between samples is a cubic spline through the smoothed points (C2: continuous heading
and curvature). Beyond the ends of a window, the line continues straight along the end heading
(negative s behind the start).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_banded, solveh_banded
from scipy.spatial import cKDTree

from planner.errors import UserError
from planner import kernels
from planner.frenet import cartesian_to_frenet_state, frenet_to_cartesian_state
from planner.kernels import spline_eval, spline_projection
from planner.route import Route
from planner.interp1d import interp as _interp

__all__ = ["ReferenceLine", "ReferenceLineParams", "smooth_polyline"]


@dataclass(frozen=True)
class ReferenceLineParams:
    """How the route is turned into a reference line (defaults suit 3-20 m vertex spacing)."""

    ds: float = 0.5  # resampling step along route arc length, m
    smooth_length_m: float = 5.0  # length scale of the curvature-change penalty, m
    max_deviation_m: float = 0.15  # cap on |smoothed - centerline| (sample-wise), m
    deviation_rounds: int = 12  # re-weighting rounds that enforce the cap
    behind_m: float = 30.0  # default window behind the ego
    ahead_m: float = 200.0  # default window ahead of the ego


def _resample(centerline: np.ndarray, ds: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ~``ds`` (uniform, ending at the route end) of polyline arc length, and their s."""
    pts = np.asarray(centerline, dtype=float)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-9])
    pts = pts[keep]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    # Uniform spacing (the smoothing kernel assumes it) that ends exactly at the route end.
    n = max(int(round(s[-1] / ds)), 1)
    st = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([_interp(st, s, pts[:, 0]), _interp(st, s, pts[:, 1])]), st


def smooth_polyline(points: np.ndarray, ds: float, smooth_length_m: float, max_deviation_m: float,
                    rounds: int = 12) -> np.ndarray:
    """Smooth equally spaced points (N, 2) with a curvature-change penalty and a deviation cap."""
    n = len(points)
    if n < 5 or smooth_length_m <= 0:
        return points.copy()
    lam = (smooth_length_m / ds) ** 6
    # D3' D3 as a symmetric banded matrix (upper form, bandwidth 3): rows of D3 are [-1, 3, -3, 1].
    kernel = np.array([-1.0, 3.0, -3.0, 1.0])
    m = n - 3
    band = np.zeros((4, n))  # band[3 - k, j] = M[j - k, j]
    for a in range(4):
        for b in range(a, 4):
            k = b - a
            # contributes kernel[a]*kernel[b] to M[r+a, r+b] for r in 0..m-1
            cols = np.arange(m) + b
            np.add.at(band[3 - k], cols, lam * kernel[a] * kernel[b])
    w = np.ones(n)
    w[:3] = w[-3:] = 50.0  # keep the free ends from drifting
    out = points
    for _ in range(max(rounds, 1)):
        ab = band.copy()
        ab[3] += w
        out = solveh_banded(ab, w[:, None] * points, check_finite=False)
        dev = np.hypot(*(out - points).T)
        over = dev > max_deviation_m
        if not over.any():
            break
        # Pull the offending samples (and their neighbours) harder toward the centerline.
        grow = np.convolve(over.astype(float), np.ones(5), mode="same") > 0
        w = np.where(grow, w * 8.0, w)
    return out


def natural_cubic_coefficients(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Piecewise-polynomial coefficients (4, n-1, d) of the C2 cubic spline through the points
    ``y`` (n, d) at the strictly increasing ``x`` (n,) with zero second derivative at both ends:
    on piece i, p(t) = c0 t^3 + c1 t^2 + c2 t + c3 with t = x - x[i].

    The same operations, in the same order, as ``scipy.interpolate.CubicSpline(x, y, axis=0,
    bc_type="natural").c`` (the tridiagonal system for the slopes, then the Hermite
    coefficients), so the numbers are scipy's; done here because importing
    `scipy.interpolate` (which pulls in scipy.optimize and scipy.special) costs each planner
    process ~0.25 s of start-up. tests/test_reference_line_spline.py compares the two."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = x.shape[0]
    dx = np.diff(x)
    dxr = dx.reshape([dx.shape[0]] + [1] * (y.ndim - 1))
    slope = np.diff(y, axis=0) / dxr
    end_d2 = np.zeros(y.shape[1:])  # the natural condition: y'' = 0 at both ends
    # Banded (1, 1) system for the slopes s at the knots; rows 1..n-2 are C2 continuity.
    A = np.zeros((3, n))
    b = np.empty((n,) + y.shape[1:], dtype=y.dtype)
    A[1, 1:-1] = 2 * (dx[:-1] + dx[1:])
    A[0, 2:] = dx[:-1]
    A[-1, :-2] = dx[1:]
    b[1:-1] = 3 * (dxr[1:] * slope[:-1] + dxr[:-1] * slope[1:])
    A[1, 0] = 2 * dx[0]
    A[0, 1] = dx[0]
    b[0] = -0.5 * end_d2 * dx[0] ** 2 + 3 * (y[1] - y[0])
    A[1, -1] = 2 * dx[-1]
    A[-1, -2] = dx[-1]
    b[-1] = 0.5 * end_d2 * dx[-1] ** 2 + 3 * (y[-1] - y[-2])
    m = b.shape[0]
    slopes = solve_banded((1, 1), A, b.reshape(m, -1), overwrite_ab=True, overwrite_b=True,
                          check_finite=False).reshape(b.shape)
    t = (slopes[:-1] + slopes[1:] - 2 * slope) / dxr
    return np.stack((t / dxr, (slope - slopes[:-1]) / dxr - t, slopes[:-1], y[:-1]))


class _Geometry:
    """Smoothed full-route geometry: stations, points, and a C2 cubic spline through them."""

    def __init__(self, route: Route, params: ReferenceLineParams) -> None:
        if not route.length_m > 0.0:
            raise UserError("route", "centerline has zero length: no reference line can be built")
        raw, s = _resample(route.centerline, params.ds)
        pts = smooth_polyline(raw, params.ds, params.smooth_length_m, params.max_deviation_m,
                              params.deviation_rounds)
        # Re-align: resampling used the route polyline's own arc length; Route.s is the same metric.
        self.s = s
        self.params = params
        # (4, K-1, 2): p(t) = c0 t^3 + c1 t^2 + c2 t + c3, t = s - s_i
        self.coef = natural_cubic_coefficients(s, pts)
        self._coef_rows = np.ascontiguousarray(self.coef.transpose(1, 0, 2))  # (K-1, 4, 2)
        self.max_deviation_m = float(np.max(np.hypot(*(pts - raw).T)))
        x, d1, d2, d3 = self.eval_spline(s)
        self.x, self.y = x[:, 0], x[:, 1]
        self.heading = np.arctan2(d1[:, 1], d1[:, 0])
        self.kappa, self.dkappa = _curvature(d1, d2, d3)
        speed = np.hypot(d1[:, 0], d1[:, 1])
        self.stretch = float(np.max(np.abs(speed - 1.0)))

    def eval_spline(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Point and first three derivatives w.r.t. s, (M, 2) each, inside [s0, s_end]."""
        i = np.minimum(np.maximum(self.s.searchsorted(s, side="right") - 1, 0), len(self.s) - 2)
        t = (s - self.s[i])[:, None]
        c = self._coef_rows[i]  # (M, 4, 2): one gather instead of four
        c0, c1, c2, c3 = c[:, 0], c[:, 1], c[:, 2], c[:, 3]
        p = ((c0 * t + c1) * t + c2) * t + c3
        d1 = (3 * c0 * t + 2 * c1) * t + c2
        d2 = 6 * c0 * t + 2 * c1
        d3 = 6 * c0
        return p, d1, d2, d3


def _curvature(d1: np.ndarray, d2: np.ndarray, d3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed curvature and its derivative w.r.t. arc length for a parametric curve (compiled,
    `planner.kernels.spline_eval.curvature`, when kernels are enabled; this is its reference)."""
    if kernels.enabled():
        return spline_eval.curvature(d1, d2, d3)
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    sp2 = d1[:, 0] ** 2 + d1[:, 1] ** 2
    sp = np.sqrt(sp2)
    kappa = cross / (sp2 * sp)
    dcross = d1[:, 0] * d3[:, 1] - d1[:, 1] * d3[:, 0]
    dot = d1[:, 0] * d2[:, 0] + d1[:, 1] * d2[:, 1]
    dkappa_dt = (dcross * sp2 - 3.0 * cross * dot) / (sp2 * sp2 * sp)
    return kappa, dkappa_dt / sp


_COARSE = 8  # samples per chord of the coarse nearest-segment pass


def _nearest_segment(px: np.ndarray, py: np.ndarray, vx: np.ndarray, vy: np.ndarray, vs: np.ndarray,
                     hint: np.ndarray | None, hint_radius_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Index, parameter t and squared distance of each point's nearest segment of a polyline;
    the first segment extends backwards and the last forwards. With ``hint`` only segments whose
    mid-s is within ``hint_radius_m`` (or, with a larger radius for coarse chords, if none) count."""
    ax, ay = vx[:-1], vy[:-1]
    ex, ey = np.diff(vx), np.diff(vy)
    len2 = ex * ex + ey * ey
    rx = px[:, None] - ax[None, :]
    ry = py[:, None] - ay[None, :]
    t = (rx * ex + ry * ey) / len2
    lo = np.zeros_like(len2)
    hi = np.ones_like(len2)
    lo[0] = -np.inf
    hi[-1] = np.inf
    t = np.minimum(np.maximum(t, lo), hi)  # = np.clip (lo <= hi), without its Python-level overhead
    d2 = (rx - t * ex) ** 2 + (ry - t * ey) ** 2
    if hint is not None:
        smid = 0.5 * (vs[:-1] + vs[1:])
        half = 0.5 * np.diff(vs)  # a chord counts if any part of it is within the radius
        far = np.abs(smid[None, :] - hint[:, None]) > hint_radius_m + half[None, :]
        d2 = np.where(far & ~far.all(axis=1)[:, None], np.inf, d2)
    k = np.argmin(d2, axis=1)
    rows = np.arange(len(px))
    return k, t[rows, k], d2[rows, k]


# Per route, the whole-route line per params (None: the default params); it is shared, a view
# nobody mutates (its lazily built k-d tree is then built once per route).
_CACHE: "weakref.WeakKeyDictionary[Route, dict[ReferenceLineParams | None, ReferenceLine]]" = weakref.WeakKeyDictionary()


class ReferenceLine:
    """A window [s_start, s_end] of a route's smoothed reference line.

    Arrays (views, every ``ds`` m inside the window): ``s`` (route arc length), ``x``, ``y``,
    ``heading`` (rad), ``kappa`` (1/m, left turn +), ``dkappa`` (1/m^2). Use
    :meth:`for_route` for the whole route and :meth:`window` / :meth:`around` per cycle.
    """

    def __init__(self, geometry: _Geometry, i0: int, i1: int) -> None:
        self._g = geometry
        self._i0, self._i1 = int(i0), int(i1)  # inclusive sample range, i1 - i0 >= 1
        sl = slice(self._i0, self._i1 + 1)
        self.s = geometry.s[sl]
        self.x = geometry.x[sl]
        self.y = geometry.y[sl]
        self.heading = geometry.heading[sl]
        self.kappa = geometry.kappa[sl]
        self.dkappa = geometry.dkappa[sl]
        self._kdtree: cKDTree | None = None  # built on the first unhinted projection
        self._s0, self._s1 = float(self.s[0]), float(self.s[-1])

    # ----- construction -------------------------------------------------------------------
    @classmethod
    def for_route(cls, route: Route, params: ReferenceLineParams | None = None) -> "ReferenceLine":
        """The whole route's reference line, smoothed once per (route, params): the same object
        each call (cached; read it, do not modify it)."""
        per_route = _CACHE.get(route)
        if per_route is None:
            per_route = _CACHE[route] = {}
        line = per_route.get(params)  # params None (the default, asked for every cycle): one lookup
        if line is None:
            key = params or ReferenceLineParams()
            line = per_route.get(key)
            if line is None:
                geom = _Geometry(route, key)
                line = per_route[key] = cls(geom, 0, len(geom.s) - 1)
            if params is None:
                per_route[None] = line
        return line

    def window(self, s_center: float, behind_m: float = 30.0, ahead_m: float = 200.0) -> "ReferenceLine":
        """A view covering [s_center - behind_m, s_center + ahead_m], clipped to the route."""
        g = self._g  # (the ndarray method: np.searchsorted's wrapper costs more than this search)
        i0 = min(max(int(g.s.searchsorted(s_center - behind_m, side="right")) - 1, 0), len(g.s) - 2)
        i1 = min(max(int(g.s.searchsorted(s_center + ahead_m, side="left")), i0 + 1), len(g.s) - 1)
        return ReferenceLine(g, i0, i1)

    def around(self, x: float, y: float, s_hint: float | None = None, behind_m: float | None = None,
               ahead_m: float | None = None, hint_radius_m: float = 50.0) -> tuple["ReferenceLine", float, float]:
        """Project (x, y) (staying near ``s_hint`` if given) and return (window, s, l) around it."""
        s, l = self.to_frenet(np.array([x]), np.array([y]), s_hint=s_hint, hint_radius_m=hint_radius_m)
        p = self._g.params
        win = self.window(float(s[0]), p.behind_m if behind_m is None else behind_m,
                          p.ahead_m if ahead_m is None else ahead_m)
        return win, float(s[0]), float(l[0])

    def _tree(self) -> cKDTree:
        if self._kdtree is None:
            self._kdtree = cKDTree(np.column_stack([self.x, self.y]))
        return self._kdtree

    # ----- properties ---------------------------------------------------------------------
    @property
    def s_start(self) -> float:
        return self._s0

    @property
    def s_end(self) -> float:
        return self._s1

    @property
    def max_deviation_m(self) -> float:
        """Largest distance between the smoothed line and the resampled route centerline."""
        return self._g.max_deviation_m

    @property
    def stretch(self) -> float:
        """max |d(arc length)/ds - 1| of the smoothed line (s is route arc length)."""
        return self._g.stretch

    # ----- evaluation ---------------------------------------------------------------------
    def _eval(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Point, d/ds, d2/ds2, d3/ds3 (each (M, 2)); straight extrapolation outside the window."""
        s = np.asarray(s, dtype=float).ravel()
        s0, s1 = self._s0, self._s1
        if kernels.enabled():  # compiled (`planner.kernels.spline_eval`): the code below is its reference
            return spline_eval.evaluate(self._g.s, self._g._coef_rows, s0, s1, s)
        sc = np.minimum(np.maximum(s, s0), s1)
        p, d1, d2, d3 = self._g.eval_spline(sc)
        out = (s < s0) | (s > s1)
        if out.any():
            d1n = d1 / np.hypot(d1[:, 0], d1[:, 1])[:, None]
            p = np.where(out[:, None], p + (s - sc)[:, None] * d1n, p)
            d1 = np.where(out[:, None], d1n, d1)
            d2 = np.where(out[:, None], 0.0, d2)
            d3 = np.where(out[:, None], 0.0, d3)
        return p, d1, d2, d3

    def evaluate(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, heading, kappa, dkappa) at arc lengths ``s`` (any shape, returned flat)."""
        if kernels.enabled():  # `_eval` and `_curvature` in one compiled call (the same numbers)
            p, d1, kappa, dkappa = spline_eval.evaluate_with_curvature(self._g.s, self._g._coef_rows, self._s0, self._s1,
                                                                       np.asarray(s, dtype=float).ravel())
            return p[:, 0], p[:, 1], np.arctan2(d1[:, 1], d1[:, 0]), kappa, dkappa
        p, d1, d2, d3 = self._eval(s)
        kappa, dkappa = _curvature(d1, d2, d3)
        return p[:, 0], p[:, 1], np.arctan2(d1[:, 1], d1[:, 0]), kappa, dkappa

    def to_cartesian(self, s: np.ndarray | float, l: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """World (x, y) of Frenet points; ``s`` and ``l`` broadcast together."""
        s, l = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(l, dtype=float))
        shape = s.shape
        p, d1, _, _ = self._eval(s.ravel())
        t = d1 / np.hypot(d1[:, 0], d1[:, 1])[:, None]
        lf = l.ravel()
        return (p[:, 0] - lf * t[:, 1]).reshape(shape), (p[:, 1] + lf * t[:, 0]).reshape(shape)

    def to_frenet(self, x: np.ndarray | float, y: np.ndarray | float, s_hint: np.ndarray | float | None = None,
                  hint_radius_m: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
        """Project world points onto the line: (s, l) with l positive to the left.

        Nearest segment of the window's polyline (with the first/last segment extended, so points
        behind the start get negative s relative to it), refined by Newton steps on the spline so
        that ``to_cartesian(*to_frenet(x, y))`` reproduces the point. ``s_hint`` (scalar or one
        per point) restricts the search to the part of the line within ``hint_radius_m`` of it
        (if that part exists in this window): use it on routes that come back near themselves.
        Without a (restricting) hint the search uses a k-d tree of the window's samples (fast for
        thousands of points)."""
        if (type(x) is np.ndarray and type(y) is np.ndarray and x.shape == y.shape and x.size
                and x.dtype == y.dtype == np.float64 and (s_hint is None or isinstance(s_hint, (float, int)))):
            # the usual call (the ego, a few obstacles; one hint): the same steps, less overhead
            s_out, l_out = self._frenet_scalar_hint(x.ravel(), y.ravel(), s_hint, hint_radius_m)
            return s_out.reshape(x.shape), l_out.reshape(x.shape)
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        shape = x.shape
        px, py = x.ravel(), y.ravel()
        hint = None
        if s_hint is not None:
            hint = np.broadcast_to(np.asarray(s_hint, dtype=float).ravel(), px.shape)
        if hint is not None and np.all(hint - hint_radius_m <= self.s_start) and np.all(hint + hint_radius_m >= self.s_end):
            hint = None  # the hint admits the whole window: no restriction
        if hint is not None and px.size and float(np.ptp(hint)) == 0.0:
            # One hint for all points (the usual case): search only that stretch of the line
            # (a sub-window, k-d tree free), instead of masking the whole line.
            h = float(hint[0])
            a = int(self.s.searchsorted(h - hint_radius_m, side="right")) - 1
            b = int(self.s.searchsorted(h + hint_radius_m, side="left"))
            a, b = max(a, 0), min(b, len(self.s) - 1)
            if b - a >= 1 and (a > 0 or b < len(self.s) - 1):
                sub = ReferenceLine(self._g, self._i0 + a, self._i0 + b)
                sub._s0, sub._s1 = self._s0, self._s1  # extrapolate only beyond THIS line's ends
                s_sub, l_sub = sub._project(px, py, a == 0, b == len(self.s) - 1)
                return s_sub.reshape(shape), l_sub.reshape(shape)
        s_out, l_out = self._project(px, py, True, True, hint, hint_radius_m)
        return s_out.reshape(shape), l_out.reshape(shape)

    def _frenet_scalar_hint(self, px: np.ndarray, py: np.ndarray, s_hint: float | None,
                            hint_radius_m: float) -> tuple[np.ndarray, np.ndarray]:
        """`to_frenet` of flat points (at least one) with one scalar hint or none: the same
        branches and arithmetic, without the broadcasting of the general case."""
        if s_hint is None:
            return self._project(px, py, True, True, None, hint_radius_m)
        h = float(s_hint)
        if h - hint_radius_m <= self._s0 and h + hint_radius_m >= self._s1:
            return self._project(px, py, True, True, None, hint_radius_m)  # the hint admits the whole window
        if h - h == 0.0:  # np.ptp of the one hint is 0 (not for a NaN or infinite hint)
            n = len(self.s)
            a = int(self.s.searchsorted(h - hint_radius_m, side="right")) - 1
            b = int(self.s.searchsorted(h + hint_radius_m, side="left"))
            a, b = max(a, 0), min(b, n - 1)
            if b - a >= 1 and (a > 0 or b < n - 1):
                if kernels.enabled() and px.size <= 32 and b - a < 4000:
                    # the sub-line's `_project` takes its compiled branch (no hint, no k-d tree):
                    # the same call on the stretch's arrays, without building the sub-line
                    return spline_projection.project(px, py, self.s[a:b + 1], self.x[a:b + 1], self.y[a:b + 1],
                                                     self._g.s, self._g._coef_rows, self._s0, self._s1, a == 0,
                                                     b == n - 1, _COARSE)
                sub = ReferenceLine(self._g, self._i0 + a, self._i0 + b)
                sub._s0, sub._s1 = self._s0, self._s1
                return sub._project(px, py, a == 0, b == n - 1)
        return self._project(px, py, True, True, np.broadcast_to(np.array([h]), px.shape), hint_radius_m)

    def _project(self, px: np.ndarray, py: np.ndarray, extend_first: bool, extend_last: bool,
                 hint: np.ndarray | None = None, hint_radius_m: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
        """Projection core of :meth:`to_frenet` on flat arrays. ``extend_first``/``extend_last``:
        whether the first/last segment extends beyond its end (true at the line's real ends)."""
        nseg = len(self.s) - 1
        tree = px.size > 32 or self._kdtree is not None or len(self.s) > 4000
        if hint is None and not tree and nseg >= 1 and kernels.enabled():
            # This branch compiled (`planner.kernels.spline_projection`): the code below is its reference.
            return spline_projection.project(px, py, self.s, self.x, self.y, self._g.s, self._g._coef_rows,
                                             self._s0, self._s1, extend_first, extend_last, _COARSE)
        if hint is None and tree:
            # Nearest vertex (k-d tree of the window, built once per window), then its two segments.
            _, kv = self._tree().query(np.column_stack([px, py]))
            seg = np.column_stack([np.maximum(kv - 1, 0), np.minimum(kv, nseg - 1)])
        else:
            # Coarse pass over chords every _COARSE samples (hint-restricted if hinted), then the
            # fine segments of the best chord and its neighbours.
            cidx = np.append(np.arange(0, nseg, _COARSE), nseg)
            kc, _, _ = _nearest_segment(px, py, self.x[cidx], self.y[cidx], self.s[cidx], hint, hint_radius_m)
            first = np.maximum(cidx[np.maximum(kc - 1, 0)], 0)
            seg = np.minimum(first[:, None] + np.arange(3 * _COARSE)[None, :], nseg - 1)  # (M, span)
        ax, ay = self.x[seg], self.y[seg]
        ex, ey = self.x[seg + 1] - ax, self.y[seg + 1] - ay
        len2 = ex * ex + ey * ey
        t = ((px[:, None] - ax) * ex + (py[:, None] - ay) * ey) / len2
        t = np.minimum(np.maximum(t, np.where((seg == 0) & extend_first, -np.inf, 0.0)),
                       np.where((seg == nseg - 1) & extend_last, np.inf, 1.0))
        d2 = (px[:, None] - ax - t * ex) ** 2 + (py[:, None] - ay - t * ey) ** 2
        if hint is not None:
            smid = 0.5 * (self.s[seg] + self.s[seg + 1])
            far = np.abs(smid - hint[:, None]) > hint_radius_m
            d2 = np.where(far & ~far.all(axis=1)[:, None], np.inf, d2)
        j = np.argmin(d2, axis=1)
        rows = np.arange(len(px))
        k = seg[rows, j]
        tk = t[rows, j]
        s = self.s[k] + tk * (self.s[k + 1] - self.s[k])
        ds_max = float(self.s[1] - self.s[0])
        # Newton on f(s) = (p - c(s)) . c'(s) = 0. The chord guess is within ~1 mm, so one step
        # usually lands within 1e-9 m; the evaluation that confirms convergence gives l too.
        for it in range(4):
            c, d1, dd, _ = self._eval(s)
            rxs, rys = px - c[:, 0], py - c[:, 1]
            f = rxs * d1[:, 0] + rys * d1[:, 1]
            fp = -(d1[:, 0] ** 2 + d1[:, 1] ** 2) + rxs * dd[:, 0] + rys * dd[:, 1]
            fp = np.where(fp < -1e-9, fp, -1.0)
            step = np.minimum(np.maximum(-f / fp, -ds_max), ds_max)
            if it == 3 or np.max(np.abs(step)) < 1e-7:
                break
            s = s + step
        tn = d1 / np.hypot(d1[:, 0], d1[:, 1])[:, None]
        l = (px - c[:, 0]) * (-tn[:, 1]) + (py - c[:, 1]) * tn[:, 0]
        return s, l

    # ----- state / path conversions ---------------------------------------------------------
    def frenet_to_cartesian_path(self, s: np.ndarray, l: np.ndarray, dl: np.ndarray, ddl: np.ndarray
                                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, yaw, kappa) of a Frenet path l(s) with derivatives l', l'' w.r.t. s."""
        s = np.asarray(s, dtype=float).ravel()
        p, d1, d2, d3 = self._eval(s)
        th = np.arctan2(d1[:, 1], d1[:, 0])
        kr, dkr = _curvature(d1, d2, d3)
        sigma = np.hypot(d1[:, 0], d1[:, 1])  # d(arc)/ds: s is route arc length, not exactly ours
        l = np.asarray(l, dtype=float).ravel()
        x = p[:, 0] - l * np.sin(th)
        y = p[:, 1] + l * np.cos(th)
        yaw, kappa = frenet_to_cartesian_state(th, kr, dkr, l, np.asarray(dl, float).ravel() / sigma,
                                               np.asarray(ddl, float).ravel() / (sigma * sigma))
        return x, y, yaw, kappa

    def frenet_state(self, x: float, y: float, yaw: float, kappa: float = 0.0,
                     s_hint: float | None = None) -> tuple[float, float, float, float]:
        """(s, l, l', l'') of a Cartesian pose (e.g. the ego) relative to this line."""
        s, l = self.to_frenet(np.array([x]), np.array([y]), s_hint=s_hint)
        _, d1, d2, d3 = self._eval(s)
        th = np.arctan2(d1[:, 1], d1[:, 0])
        kr, dkr = _curvature(d1, d2, d3)
        sigma = np.hypot(d1[:, 0], d1[:, 1])
        dl, ddl = cartesian_to_frenet_state(th, kr, dkr, l, np.array([yaw]), np.array([kappa]))
        return float(s[0]), float(l[0]), float(dl[0] * sigma[0]), float(ddl[0] * sigma[0] ** 2)
