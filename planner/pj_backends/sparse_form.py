"""The piecewise-jerk QP as a generic sparse QP (PIQP / qpsolvers form), assembled vectorised.

    minimise 1/2 y' P y + q' y   s.t.  A y = b (dynamics, initial state),  G y <= h (jerk),
                                       lb <= y <= ub

Variables are scaled per block, z = d * y: Apollo's {1, 10, 100} scaling (x, 10 x', 100 x'').
Measured on 100/200-knot path and 41/81-knot speed problems: PIQP's own Ruiz equilibration
makes variable scaling nearly neutral (8-14 iterations for every choice tried: none, bound
magnitudes, Apollo's); Apollo's factors were as fast as any and keep the solver's absolute
tolerance meaningful for the small l' / l'' of paths. The constant equality/jerk structure is
cached per ``(n, step)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from planner.pj_backends.data import PjData

SCALE = (1.0, 0.1, 0.01)


@lru_cache(maxsize=64)
def structure(n: int, step: float) -> dict[str, np.ndarray]:
    """Constant sparsity + values of the equality (dynamics + init) and jerk matrices, and the
    Hessian's index pattern, for ``n`` knots at spacing ``step``. Arrays are read-only."""
    i = np.arange(n - 1)
    ix, idx, iddx = i, n + i, 2 * n + i  # columns of x_i, x'_i, x''_i
    # Velocity rows r = i: x'_{i+1} - x'_i - step/2 x''_i - step/2 x''_{i+1} = 0
    # Position rows r = n-1+i: x_{i+1} - x_i - step x'_i - step^2/3 x''_i - step^2/6 x''_{i+1} = 0
    rv = i
    rp = n - 1 + i
    rows = [rv, rv, rv, rv, rp, rp, rp, rp, rp]
    cols = [idx + 1, idx, iddx, iddx + 1, ix + 1, ix, idx, iddx, iddx + 1]
    vals = [1.0, -1.0, -step / 2, -step / 2, 1.0, -1.0, -step, -step * step / 3, -step * step / 6]
    r_init = 2 * (n - 1) + np.arange(3)
    a_rows = np.concatenate([np.concatenate(rows), r_init])
    a_cols = np.concatenate([np.concatenate(cols), np.array([0, n, 2 * n])])
    a_vals = np.concatenate([np.concatenate([np.full(n - 1, v) for v in vals]), np.ones(3)])
    A = sp.csc_matrix((a_vals, (a_rows, a_cols)), shape=(2 * (n - 1) + 3, 3 * n))
    A.sort_indices()
    # Jerk rows: +(x''_{i+1} - x''_i) <= hi*step  and  -(x''_{i+1} - x''_i) <= -lo*step
    g_rows = np.concatenate([i, i, n - 1 + i, n - 1 + i])
    g_cols = np.concatenate([iddx + 1, iddx, iddx + 1, iddx])
    g_vals = np.concatenate([np.ones(n - 1), -np.ones(n - 1), -np.ones(n - 1), np.ones(n - 1)])
    G = sp.csc_matrix((g_vals, (g_rows, g_cols)), shape=(2 * (n - 1), 3 * n))
    G.sort_indices()
    # Hessian pattern: full diagonal + symmetric x'' off-diagonal (jerk) entries.
    d = np.arange(3 * n)
    p_rows = np.concatenate([d, iddx, iddx + 1])
    p_cols = np.concatenate([d, iddx + 1, iddx])
    # CSC order of those entries (column-major, rows ascending), so P is built without a COO sort.
    p_perm = np.lexsort((p_rows, p_cols))
    p_indptr = np.concatenate([[0], np.cumsum(np.bincount(p_cols, minlength=3 * n))])
    out = {
        "p_perm": p_perm, "p_indices": p_rows[p_perm], "p_indptr": p_indptr,
        "A_data": A.data, "A_indices": A.indices, "A_indptr": A.indptr,
        "A_col": np.repeat(np.arange(3 * n), np.diff(A.indptr)),
        "G_data": G.data, "G_indices": G.indices, "G_indptr": G.indptr,
        "G_col": np.repeat(np.arange(3 * n), np.diff(G.indptr)),
        "p_rows": p_rows, "p_cols": p_cols,
    }
    return out  # shared across calls: never mutated


@dataclass
class SparseQp:
    """The assembled vectors (P's values in the cached pattern ``st``), the scaling ``d``."""

    st: dict[str, np.ndarray]
    d: np.ndarray
    p_data: np.ndarray
    q: np.ndarray
    b: np.ndarray
    h: np.ndarray
    lb: np.ndarray
    ub: np.ndarray

    def matrices(self, n: int) -> tuple[sp.csc_matrix, sp.csc_matrix, sp.csc_matrix]:
        """Fresh P, A, G (index arrays copied: the cached structure is never handed out)."""
        st, d = self.st, self.d
        P = sp.csc_matrix((self.p_data.copy(), st["p_indices"].copy(), st["p_indptr"].copy()), shape=(3 * n, 3 * n))
        A = sp.csc_matrix((st["A_data"] * d[st["A_col"]], st["A_indices"].copy(), st["A_indptr"].copy()),
                          shape=(2 * (n - 1) + 3, 3 * n))
        G = sp.csc_matrix((st["G_data"] * d[st["G_col"]], st["G_indices"].copy(), st["G_indptr"].copy()),
                          shape=(2 * (n - 1), 3 * n))
        return P, A, G


def assemble(data: PjData, scale: bool) -> SparseQp:
    """The sparse form of ``data`` (scaled variables y = z / d when ``scale``)."""
    n, step = data.n, data.step
    st = structure(n, step)
    sc = SCALE if scale else (1.0, 1.0, 1.0)
    d = np.repeat(np.asarray(sc), n)
    w_j = data.w_j
    # 1/2 y' P y + q' y with P = 2 D H D, q = D lin.
    dd = d[2 * n:]
    jdiag = np.zeros(n)
    jdiag[:-1] += w_j
    jdiag[1:] += w_j
    pdiag = 2.0 * d * d * data.diag
    pdiag[2 * n:] += 2.0 * dd * dd * jdiag
    off = -2.0 * w_j * dd[:-1] * dd[1:]
    p_data = np.concatenate([pdiag, off, off])[st["p_perm"]]
    q = d * data.lin
    b = np.zeros(2 * (n - 1) + 3)
    x0, dx0, ddx0 = data.x_init
    b[-3:] = (x0, dx0, ddx0)
    jlo, jhi = data.jerk
    h = np.concatenate([np.full(n - 1, jhi * step), np.full(n - 1, -jlo * step)])
    lb = data.lo.reshape(-1) / d
    ub = data.hi.reshape(-1) / d
    # The pinned initial state must lie inside the knot-0 box exactly (it may sit within 1e-9).
    for k, v in enumerate((x0, dx0, ddx0)):
        lb[k * n] = min(lb[k * n], v / sc[k])
        ub[k * n] = max(ub[k * n], v / sc[k])
    if not np.isfinite(jhi):
        h[: n - 1] = np.inf
    if not np.isfinite(jlo):
        h[n - 1:] = np.inf
    return SparseQp(st, d, p_data, q, b, h, lb, ub)
