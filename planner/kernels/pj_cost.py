"""The piecewise-jerk QP's cost folded into a diagonal, a linear term and a constant
(`planner.piecewise_jerk`'s ``_cost_terms``, before the end-state terms):

    diag = [w_x, w_dx, w_ddx] per block + w_ref,k;   lin = -2 w_ref,k r_k;   const = sum_k sum_i w r^2

for the three tracking terms k (x, x', x'') whose reference is given and whose weights are not all
zero (``has[k]``). The reference is the numpy code the planner ran. The compiled loop does the
same operations per element ((2 w) r, (w r) r) and each block's constant is summed in numpy's own
order (its pairwise summation: eight running partial sums over blocks of up to 128 elements,
combined as ((p0 + p1) + (p2 + p3)) + ((p4 + p5) + (p6 + p7)), larger arrays halved at a multiple
of 8), so both give the same numbers bit for bit (tests/test_kernels_qp_build.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels

__all__ = ["cost_terms", "cost_terms_kernel", "cost_terms_reference"]


def cost_terms_reference(base: np.ndarray, r0: np.ndarray, w0: np.ndarray, r1: np.ndarray, w1: np.ndarray,
                         r2: np.ndarray, w2: np.ndarray, has: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The numpy definition: ``base`` (3,) the plain weights w_x, w_dx, w_ddx; ``r0``/``w0``,
    ``r1``/``w1``, ``r2``/``w2`` (n,) the x, x', x'' tracking references and weights; ``has``
    (3,) whether each reference is given (a term counts when it is and its weights are not all
    zero). Returns diag (3n,), lin (3n,) and the constant."""
    n = r0.shape[0]
    diag = np.empty(3 * n)
    lin = np.zeros(3 * n)
    const = 0.0
    for k in range(3):
        diag[k * n:(k + 1) * n] = base[k]
    for k, (r, wv) in enumerate(((r0, w0), (r1, w1), (r2, w2))):
        if not has[k] or not wv.any():
            continue
        diag[k * n:(k + 1) * n] += wv
        lin[k * n:(k + 1) * n] -= 2.0 * wv * r
        const += float((wv * r * r).sum())
    return diag, lin, const


@kernels.jit
def cost_terms_kernel(base, r0, w0, r1, w1, r2, w2, has):  # pragma: no cover - compiled
    # The compiled loop, public so that other kernels call it (`planner.kernels.pj_direct`).
    n = r0.shape[0]
    diag = np.empty(3 * n)
    lin = np.zeros(3 * n)
    const = 0.0
    sq = np.empty(n)
    for k in range(3):
        if k == 0:
            ref, wv = r0, w0
        elif k == 1:
            ref, wv = r1, w1
        else:
            ref, wv = r2, w2
        o = k * n
        active = False
        if has[k]:
            for i in range(n):
                if wv[i] != 0.0:  # ndarray.any(): NaN counts
                    active = True
                    break
        if not active:
            for i in range(n):
                diag[o + i] = base[k]
            continue
        for i in range(n):
            w = wv[i]
            r = ref[i]
            diag[o + i] = base[k] + w
            lin[o + i] = 0.0 - (2.0 * w) * r
            sq[i] = (w * r) * r
        # numpy's pairwise sum of sq (loops_utils.h: pairwise_sum), iteratively: a stack of
        # (start, length) blocks, leaves of <= 128 elements summed with 8 accumulators.
        stack_lo = np.empty(64, np.int64)
        stack_n = np.empty(64, np.int64)
        vals = np.empty(64)
        state = np.zeros(64, np.int64)  # 0: not expanded, 1: left done
        top = 0
        stack_lo[0], stack_n[0], state[0] = 0, n, 0
        result = 0.0
        while top >= 0:
            lo, m = stack_lo[top], stack_n[top]
            if m <= 128:
                if m < 8:
                    res = 0.0
                    for i in range(m):
                        res += sq[lo + i]
                else:
                    p0, p1, p2, p3 = sq[lo], sq[lo + 1], sq[lo + 2], sq[lo + 3]
                    p4, p5, p6, p7 = sq[lo + 4], sq[lo + 5], sq[lo + 6], sq[lo + 7]
                    i = 8
                    end = m - (m % 8)
                    while i < end:
                        p0 += sq[lo + i]
                        p1 += sq[lo + i + 1]
                        p2 += sq[lo + i + 2]
                        p3 += sq[lo + i + 3]
                        p4 += sq[lo + i + 4]
                        p5 += sq[lo + i + 5]
                        p6 += sq[lo + i + 6]
                        p7 += sq[lo + i + 7]
                        i += 8
                    res = ((p0 + p1) + (p2 + p3)) + ((p4 + p5) + (p6 + p7))
                    while i < m:
                        res += sq[lo + i]
                        i += 1
                top -= 1
                # hand the leaf's value to its parent
                while True:
                    if top < 0:
                        result = res
                        break
                    if state[top] == 0:  # it was the left half: now the right half
                        vals[top] = res
                        state[top] = 1
                        n2 = stack_n[top] // 2
                        n2 -= n2 % 8
                        top += 1
                        stack_lo[top], stack_n[top], state[top] = stack_lo[top - 1] + n2, stack_n[top - 1] - n2, 0
                        break
                    res = vals[top] + res  # both halves done
                    top -= 1
            else:
                n2 = m // 2
                n2 -= n2 % 8
                top += 1
                stack_lo[top], stack_n[top], state[top] = lo, n2, 0
        const += result
    return diag, lin, const


def cost_terms(base: np.ndarray, r0: np.ndarray, w0: np.ndarray, r1: np.ndarray, w1: np.ndarray,
               r2: np.ndarray, w2: np.ndarray, has: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(diag, lin, const) of `cost_terms_reference` (compiled when `planner.kernels.enabled`)."""
    if not kernels.enabled():
        return cost_terms_reference(base, r0, w0, r1, w1, r2, w2, has)
    c = np.ascontiguousarray
    diag, lin, const = cost_terms_kernel(c(base, dtype=np.float64), c(r0, dtype=np.float64),
                                            c(w0, dtype=np.float64), c(r1, dtype=np.float64),
                                            c(w1, dtype=np.float64), c(r2, dtype=np.float64),
                                            c(w2, dtype=np.float64), c(has, dtype=np.bool_))
    return diag, lin, float(const)
