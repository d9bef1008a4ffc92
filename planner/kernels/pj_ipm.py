"""A structured interior-point solver for the piecewise-jerk QP (`planner.piecewise_jerk`).

Formulation. The knot state is z_i = (x_i, x'_i, x''_i), i = 0..n-1, and the jerk between knots
j_i = (x''_{i+1} - x''_i) / h, i = 0..n-2, is the control. The module docstring of
`planner.piecewise_jerk` writes the knot links as two equalities; with the jerk as the control
they are exactly the triple integrator

    z_{i+1} = A z_i + B j_i,   A = [[1, h, h^2/2], [0, 1, h], [0, 0, 1]],  B = (h^3/6, h^2/2, h),

(x_{i+1} = x_i + h x'_i + h^2/3 x''_i + h^2/6 x''_{i+1} with x''_{i+1} = x''_i + h j_i), and z_0 is
the pinned initial state. The cost is separable:

    sum_i  z_i' diag(qd_i) z_i + ql_i' z_i   +   w_j sum_i j_i^2          (no 1/2 factor)

(w_j = w_dddx: w_dddx ((x''_{i+1} - x''_i) / h)^2 = w_dddx j_i^2). Inequalities: box bounds
lo_i <= z_i <= hi_i for i >= 1 (knot 0 is pinned; the caller checks it lies in its box) and
jlo <= j_i <= jhi; infinite bounds are absent.

Method: Mehrotra predictor-corrector primal-dual interior point with slacks (infeasible start in
the inequalities, the dynamics held exactly: the iterate is always the simulation of its
jerks from z_0). Each Newton step is an equality-constrained LQ problem in (dz, dj) with the
barrier terms lambda/s added to the diagonal; it is solved exactly by a Riccati recursion
(backward factor with 3x3 matrices, a backward pass for the linear terms, a forward roll-out),
O(n) per step, and the factor is shared by the predictor and the corrector. The dual residual is
the reduced gradient g_j + B' p_{i+1} with the adjoint p_i = g_z,i + A' p_{i+1} (p are the
dynamics multipliers, returned for KKT checks).

Stopping (all three): primal residual max |y - lo - s| <= eps (1 + max |bound|), reduced gradient
<= eps (1 + max |gradient term|), average complementarity s lambda <= eps_mu (1 + |cost|) / m.
Status: 0 solved, 1 max iterations, 2 primal infeasible (the inequality residual stays while the
multipliers blow up), 3 numerical trouble (step length collapsed / non-finite).

There is no numpy reference of this loop: the reference is PIQP on the same problem
(tests/test_pj_ipm.py compares solutions, objectives, KKT residuals and infeasibility).
"""

from __future__ import annotations

import numpy as np

from planner import kernels

SOLVED, MAX_ITER, PRIMAL_INFEASIBLE, NUMERICAL = 0, 1, 2, 3
STATUS_NAMES = ("solved", "max_iter_reached", "primal_infeasible", "numerics")


@kernels.jit
def ipm_loop(h, z0, qd, ql, wj, const, lo, hi, jlo, jhi, eps, eps_d, eps_mu, eps_stall, max_iter, y, lam, p_out):
    """The solver loop (numba). Unknowns y (4, n): rows x, x', x'' at the knots and, in row 3,
    the jerk j_i (i < n-1; y[3, n-1] unused). Constraints (side 0: y >= lo, side 1: y <= hi) as
    c (y - b) - s = 0, s >= 0, with c = +1 / -1 and multipliers lam (2, 4, n) >= 0; an absent
    bound has mask f = 0, s = 1, lam = 0 and stays inert, so the loops have no branches. Writes
    y, lam and the adjoint p_out (3, n); returns (status, iterations)."""
    n = qd.shape[1]
    m = n - 1
    h2 = h * h
    A01, A02, A12 = h, 0.5 * h2, h
    B0, B1, B2 = h2 * h / 6.0, 0.5 * h2, h
    H = np.zeros((4, n))  # stage Hessian diagonal (cost has no 1/2: 2 qd, 2 wj)
    lin = np.zeros((4, n))
    bd = np.zeros((2, 4, n))
    f = np.zeros((2, 4, n))
    bscale = 0.0
    ncon = 0
    for r in range(4):
        for i in range(n):
            if r < 3:
                H[r, i] = 2.0 * qd[r, i]
                lin[r, i] = ql[r, i]
                b_lo, b_hi = lo[r, i], hi[r, i]
                use = i >= 1  # knot 0 is pinned
            else:
                H[r, i] = 2.0 * wj
                b_lo, b_hi = jlo, jhi
                use = i < m
            if use and np.isfinite(b_lo):
                bd[0, r, i] = b_lo
                f[0, r, i] = 1.0
                bscale = max(bscale, abs(b_lo))
                ncon += 1
            if use and np.isfinite(b_hi):
                bd[1, r, i] = b_hi
                f[1, r, i] = 1.0
                bscale = max(bscale, abs(b_hi))
                ncon += 1

    # Initial point: zero jerk (clipped into its bounds), simulated.
    j0 = 0.0
    if np.isfinite(jlo) and j0 < jlo:
        j0 = jlo
    if np.isfinite(jhi) and j0 > jhi:
        j0 = jhi
    y[:, :] = 0.0
    for i in range(m):
        y[3, i] = j0
    y[0, 0], y[1, 0], y[2, 0] = z0[0], z0[1], z0[2]
    for i in range(m):
        y[0, i + 1] = y[0, i] + A01 * y[1, i] + A02 * y[2, i] + B0 * y[3, i]
        y[1, i + 1] = y[1, i] + A12 * y[2, i] + B1 * y[3, i]
        y[2, i + 1] = y[2, i] + B2 * y[3, i]
    s = np.ones((2, 4, n))
    for sd in range(2):
        c = 1.0 - 2.0 * sd
        for r in range(4):
            for i in range(n):
                lam[sd, r, i] = f[sd, r, i]
                s[sd, r, i] = max(f[sd, r, i] * c * (y[r, i] - bd[sd, r, i]), 1.0)

    rp = np.zeros((2, 4, n))
    rc = np.zeros((2, 4, n))
    inv_s = np.zeros((2, 4, n))
    ds = np.zeros((2, 4, n))
    dl = np.zeros((2, 4, n))
    g = np.zeros((4, n))
    q = np.zeros((4, n))
    dy = np.zeros((4, n))
    Qd = np.zeros((4, n))
    Kg = np.zeros((m, 3))
    Mg = np.zeros(m)
    reg = 1e-12
    status = MAX_ITER
    it = 0
    best_rd = np.inf
    stall = 0
    loose = False
    a_max = 1.0
    start = True  # the first Newton step only places the starting point (Mehrotra's heuristic)
    while it <= max_iter:
        # Residuals, gradient of the Lagrangian (without the dynamics), complementarity.
        rpmax = 0.0
        comp = 0.0
        gscale = 0.0
        cost = 0.0
        lmax = 0.0
        for r in range(4):
            for i in range(n):
                yy = y[r, i]
                gg = H[r, i] * yy + lin[r, i]
                cost += (0.5 * H[r, i] * yy + lin[r, i]) * yy
                gscale = max(gscale, abs(gg))
                g[r, i] = gg
        for sd in range(2):
            c = 1.0 - 2.0 * sd
            for r in range(4):
                for i in range(n):
                    rr = f[sd, r, i] * (c * (y[r, i] - bd[sd, r, i]) - s[sd, r, i])
                    rp[sd, r, i] = rr
                    rpmax = max(rpmax, abs(rr))
                    la = lam[sd, r, i]
                    comp += s[sd, r, i] * la
                    g[r, i] -= c * la
                    lmax = max(lmax, la)
        # Reduced gradient through the adjoint p_i = g_i + A' p_{i+1} (rows 0-2; row 3 the jerk).
        p0, p1, p2 = g[0, n - 1], g[1, n - 1], g[2, n - 1]
        p_out[0, n - 1], p_out[1, n - 1], p_out[2, n - 1] = p0, p1, p2
        rd = 0.0
        dscale = max(gscale, lmax)
        for i in range(m - 1, -1, -1):
            rd = max(rd, abs(g[3, i] + B0 * p0 + B1 * p1 + B2 * p2))
            dscale = max(dscale, abs(B0 * p0) + abs(B1 * p1) + abs(B2 * p2))
            p2 = g[2, i] + A02 * p0 + A12 * p1 + p2
            p1 = g[1, i] + A01 * p0 + p1
            p0 = g[0, i] + p0
            p_out[0, i], p_out[1, i], p_out[2, i] = p0, p1, p2
        mu_avg = comp / ncon if ncon > 0 else 0.0
        if not (np.isfinite(rpmax) and np.isfinite(rd) and np.isfinite(mu_avg)):
            status = NUMERICAL
            break
        pc_ok = rpmax <= eps * (1.0 + bscale) and comp <= eps_mu * (1.0 + abs(cost + const))
        if pc_ok and rd <= eps_d * (1.0 + dscale):
            status = SOLVED
            break
        # Once primal and complementarity have converged, the barrier terms lambda / s of the
        # active bounds grow past 1e15 and the Newton step (hence the reduced gradient) stops
        # improving, at ~1e-8 of its scale: four iterations without halving it and within
        # eps_stall of the scale end the solve as solved.
        loose = pc_ok and rd <= eps_stall * (1.0 + dscale)
        if pc_ok:
            if rd < 0.5 * best_rd:
                best_rd = rd
                stall = 0
            else:
                stall += 1
            if stall >= 4 and loose:
                status = SOLVED
                break
        if it >= 25 and rpmax > 1e-6 * (1.0 + bscale) and lmax > 1e10 * (1.0 + gscale):
            status = PRIMAL_INFEASIBLE
            break
        if it == max_iter:
            if loose:
                status = SOLVED
            break
        it += 1

        # Barrier terms and the Riccati factor of the Newton system.
        for r in range(4):
            for i in range(n):
                Qd[r, i] = H[r, i] + reg
        for sd in range(2):
            for r in range(4):
                for i in range(n):
                    iv = 1.0 / s[sd, r, i]
                    inv_s[sd, r, i] = iv
                    Qd[r, i] += lam[sd, r, i] * iv
        V00, V11, V22 = Qd[0, n - 1], Qd[1, n - 1], Qd[2, n - 1]
        V01 = 0.0
        V02 = 0.0
        V12 = 0.0
        for i in range(m - 1, -1, -1):
            VB0 = V00 * B0 + V01 * B1 + V02 * B2
            VB1 = V01 * B0 + V11 * B1 + V12 * B2
            VB2 = V02 * B0 + V12 * B1 + V22 * B2
            M = Qd[3, i] + B0 * VB0 + B1 * VB1 + B2 * VB2
            # K = B' V A / M (V symmetric: B' V = VB').
            K0 = VB0 / M
            K1 = (A01 * VB0 + VB1) / M
            K2 = (A02 * VB0 + A12 * VB1 + VB2) / M
            Kg[i, 0], Kg[i, 1], Kg[i, 2] = K0, K1, K2
            Mg[i] = M
            if i >= 1:
                # A' V A with A's columns e0, (h, 1, 0), (h^2/2, h, 1).
                c10 = A01 * V00 + V01
                c11 = A01 * V01 + V11
                c12 = A01 * V02 + V12
                c20 = A02 * V00 + A12 * V01 + V02
                c21 = A02 * V01 + A12 * V11 + V12
                c22 = A02 * V02 + A12 * V12 + V22
                W11 = A01 * c10 + c11
                W12 = A01 * c20 + c21
                W22 = A02 * c20 + A12 * c21 + c22
                V00, V01, V02 = Qd[0, i] + V00 - M * K0 * K0, c10 - M * K0 * K1, c20 - M * K0 * K2
                V11, V12, V22 = Qd[1, i] + W11 - M * K1 * K1, W12 - M * K1 * K2, Qd[2, i] + W22 - M * K2 * K2

        sigma_mu = 0.0
        for corr in range(1 if start else 3):
            if corr >= 1:
                # Largest step keeping s, lam >= 0 (capped at 1 for the affine step, 1 / 0.995
                # for the final one).
                a_max = 1.0 if corr == 1 else 1.0 / 0.995
                for sd in range(2):
                    for r in range(4):
                        for i in range(n):
                            if ds[sd, r, i] < 0.0:
                                a_max = min(a_max, -s[sd, r, i] / ds[sd, r, i])
                            if dl[sd, r, i] < 0.0:
                                a_max = min(a_max, -lam[sd, r, i] / dl[sd, r, i])
                if corr == 2:
                    break
                # Mehrotra's centring sigma = (mu_aff / mu)^3 from the affine step.
                a_aff = a_max
                comp_aff = 0.0
                for sd in range(2):
                    for r in range(4):
                        for i in range(n):
                            comp_aff += (s[sd, r, i] + a_aff * ds[sd, r, i]) * (lam[sd, r, i] + a_aff * dl[sd, r, i])
                ratio = comp_aff / comp if comp > 0.0 else 0.0
                sigma_mu = ratio * ratio * ratio * mu_avg
            # Complementarity right-hand side (predictor s lam; corrector + ds dl - sigma mu) and
            # the linear terms of the LQ step problem.
            for r in range(4):
                for i in range(n):
                    q[r, i] = g[r, i]
            for sd in range(2):
                c = 1.0 - 2.0 * sd
                for r in range(4):
                    for i in range(n):
                        rcc = s[sd, r, i] * lam[sd, r, i]
                        if corr == 1:
                            rcc += ds[sd, r, i] * dl[sd, r, i] - sigma_mu
                        rcc *= f[sd, r, i]
                        rc[sd, r, i] = rcc
                        q[r, i] += c * (rcc + lam[sd, r, i] * rp[sd, r, i]) * inv_s[sd, r, i]
            # Backward pass for the linear terms, forward roll-out.
            v0, v1, v2 = q[0, n - 1], q[1, n - 1], q[2, n - 1]
            for i in range(m - 1, -1, -1):
                mm = q[3, i] + B0 * v0 + B1 * v1 + B2 * v2
                Mg_k = mm / Mg[i]
                dy[3, i] = Mg_k  # k_i, replaced by the step in the roll-out
                if i >= 1:
                    w1 = A01 * v0 + v1
                    w2 = A02 * v0 + A12 * v1 + v2
                    v0, v1, v2 = q[0, i] + v0 - Kg[i, 0] * mm, q[1, i] + w1 - Kg[i, 1] * mm, q[2, i] + w2 - Kg[i, 2] * mm
            dy[0, 0] = 0.0
            dy[1, 0] = 0.0
            dy[2, 0] = 0.0
            for i in range(m):
                d = -(Kg[i, 0] * dy[0, i] + Kg[i, 1] * dy[1, i] + Kg[i, 2] * dy[2, i] + dy[3, i])
                dy[3, i] = d
                dy[0, i + 1] = dy[0, i] + A01 * dy[1, i] + A02 * dy[2, i] + B0 * d
                dy[1, i + 1] = dy[1, i] + A12 * dy[2, i] + B1 * d
                dy[2, i + 1] = dy[2, i] + B2 * d
            dy[3, m] = 0.0
            # Slack and multiplier steps.
            for sd in range(2):
                c = 1.0 - 2.0 * sd
                for r in range(4):
                    for i in range(n):
                        dss = f[sd, r, i] * (c * dy[r, i] + rp[sd, r, i])
                        ds[sd, r, i] = dss
                        dl[sd, r, i] = -(rc[sd, r, i] + lam[sd, r, i] * dss) * inv_s[sd, r, i]

        if start:
            # Full affine step in y; slacks and multipliers shifted into the interior and
            # balanced (Mehrotra's starting-point heuristic).
            start = False
            smin = 0.0
            lmin = 0.0
            for r in range(4):
                for i in range(n):
                    y[r, i] += dy[r, i]
            for sd in range(2):
                for r in range(4):
                    for i in range(n):
                        s[sd, r, i] += ds[sd, r, i]
                        lam[sd, r, i] += dl[sd, r, i]
                        if f[sd, r, i] > 0.0:
                            smin = min(smin, s[sd, r, i])
                            lmin = min(lmin, lam[sd, r, i])
            ds0 = -1.5 * smin + 1e-3
            dl0 = -1.5 * lmin + 1e-3
            sdot = 0.0
            ssum = 0.0
            lsum = 0.0
            for sd in range(2):
                for r in range(4):
                    for i in range(n):
                        fa = f[sd, r, i]
                        s[sd, r, i] += fa * ds0
                        lam[sd, r, i] += fa * dl0
                        sdot += fa * s[sd, r, i] * lam[sd, r, i]
                        ssum += fa * s[sd, r, i]
                        lsum += fa * lam[sd, r, i]
            if ncon > 0:
                ds1 = 0.5 * sdot / lsum
                dl1 = 0.5 * sdot / ssum
                for sd in range(2):
                    for r in range(4):
                        for i in range(n):
                            s[sd, r, i] += f[sd, r, i] * ds1
                            lam[sd, r, i] += f[sd, r, i] * dl1
            continue
        # Step length: fraction to the boundary, one length for primal and dual.
        alpha = 0.995 * a_max
        if not np.isfinite(alpha) or alpha < 1e-12:
            status = SOLVED if loose else NUMERICAL
            break
        for r in range(4):
            for i in range(n):
                y[r, i] += alpha * dy[r, i]
        for sd in range(2):
            for r in range(4):
                for i in range(n):
                    s[sd, r, i] += alpha * ds[sd, r, i]
                    lam[sd, r, i] += alpha * dl[sd, r, i]
    return status, it


def solve(h: float, z0: np.ndarray, qd: np.ndarray, ql: np.ndarray, wj: float, lo: np.ndarray, hi: np.ndarray,
          jlo: float, jhi: float, *, const: float = 0.0, eps: float = 1e-9, eps_d: float = 1e-9, eps_mu: float = 1e-11,
          eps_stall: float = 1e-7, max_iter: int = 80) -> dict[str, object]:
    """Solve the piecewise-jerk QP of the module docstring.

    ``qd``, ``ql``, ``lo``, ``hi``: (3, n) float arrays (rows x, x', x''); ``z0`` (3,); ``const``
    the cost's constant (for the relative complementarity tolerance only).
    Returns {"status": name, "iterations", "z": (3, n), "j": (n-1,), "lam_lo"/"lam_hi" (3, n),
    "lam_jlo"/"lam_jhi" (n-1,), "adjoint" (3, n)}.
    """
    n = qd.shape[1]
    y = np.empty((4, n))
    lam = np.zeros((2, 4, n))
    p = np.zeros((3, n))
    f64 = np.float64
    status, it = ipm_loop(float(h), np.ascontiguousarray(z0, dtype=f64), np.ascontiguousarray(qd, dtype=f64),
                      np.ascontiguousarray(ql, dtype=f64), float(wj), float(const), np.ascontiguousarray(lo, dtype=f64),
                      np.ascontiguousarray(hi, dtype=f64), float(jlo), float(jhi), float(eps), float(eps_d),
                      float(eps_mu), float(eps_stall), int(max_iter), y, lam, p)
    return {"status": STATUS_NAMES[status], "iterations": int(it), "z": y[:3], "j": y[3, :n - 1],
            "lam_lo": lam[0, :3], "lam_hi": lam[1, :3], "lam_jlo": lam[0, 3, :n - 1], "lam_jhi": lam[1, 3, :n - 1],
            "adjoint": p}
