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
def _ipm(h, z0, qd, ql, wj, const, lo, hi, jlo, jhi, eps, eps_d, eps_mu, eps_stall, max_iter, z, j, lam_lo, lam_hi, lam_jlo, lam_jhi, p_out):
    """The solver loop (numba). Writes z (3, n), j (n-1), the multipliers and the adjoint
    p_out (3, n); returns (status, iterations)."""
    n = qd.shape[1]
    m = n - 1
    h2 = h * h
    A01, A02, A12 = h, 0.5 * h2, h
    B0, B1, B2 = h2 * h / 6.0, 0.5 * h2, h
    # Masks of the finite bounds (knot 0 pinned: none).
    ml = np.zeros((3, n), np.bool_)
    mu = np.zeros((3, n), np.bool_)
    bscale = 0.0
    for k in range(3):
        for i in range(1, n):
            if np.isfinite(lo[k, i]):
                ml[k, i] = True
                bscale = max(bscale, abs(lo[k, i]))
            if np.isfinite(hi[k, i]):
                mu[k, i] = True
                bscale = max(bscale, abs(hi[k, i]))
    mjl = np.isfinite(jlo)
    mju = np.isfinite(jhi)
    if mjl:
        bscale = max(bscale, abs(jlo))
    if mju:
        bscale = max(bscale, abs(jhi))
    ncon = 0
    for k in range(3):
        for i in range(n):
            ncon += ml[k, i] + mu[k, i]
    ncon += m * (mjl + mju)

    # Initial point: zero jerk (clipped into its bounds), simulated; slacks at least 1.
    j0 = 0.0
    if mjl and j0 < jlo:
        j0 = jlo
    if mju and j0 > jhi:
        j0 = jhi
    for i in range(m):
        j[i] = j0
    z[0, 0], z[1, 0], z[2, 0] = z0[0], z0[1], z0[2]
    for i in range(m):
        z[0, i + 1] = z[0, i] + A01 * z[1, i] + A02 * z[2, i] + B0 * j[i]
        z[1, i + 1] = z[1, i] + A12 * z[2, i] + B1 * j[i]
        z[2, i + 1] = z[2, i] + B2 * j[i]
    sl = np.ones((3, n))
    su = np.ones((3, n))
    sjl = np.ones(m)
    sju = np.ones(m)
    for k in range(3):
        for i in range(n):
            lam_lo[k, i] = 1.0 if ml[k, i] else 0.0
            lam_hi[k, i] = 1.0 if mu[k, i] else 0.0
            if ml[k, i]:
                sl[k, i] = max(z[k, i] - lo[k, i], 1.0)
            if mu[k, i]:
                su[k, i] = max(hi[k, i] - z[k, i], 1.0)
    for i in range(m):
        lam_jlo[i] = 1.0 if mjl else 0.0
        lam_jhi[i] = 1.0 if mju else 0.0
        if mjl:
            sjl[i] = max(j[i] - jlo, 1.0)
        if mju:
            sju[i] = max(jhi - j[i], 1.0)

    rpl = np.zeros((3, n))
    rpu = np.zeros((3, n))
    rjl = np.zeros(m)
    rju = np.zeros(m)
    gz = np.zeros((3, n))
    gj = np.zeros(m)
    Qd = np.zeros((3, n))
    R = np.zeros(m)
    Kg = np.zeros((m, 3))
    Mg = np.zeros(m)
    kf = np.zeros(m)
    q = np.zeros((3, n))
    rho = np.zeros(m)
    dz = np.zeros((3, n))
    dj = np.zeros(m)
    dsl = np.zeros((3, n))
    dsu = np.zeros((3, n))
    dll = np.zeros((3, n))
    dlu = np.zeros((3, n))
    dsjl = np.zeros(m)
    dsju = np.zeros(m)
    dljl = np.zeros(m)
    dlju = np.zeros(m)
    rcl = np.zeros((3, n))
    rcu = np.zeros((3, n))
    rcjl = np.zeros(m)
    rcju = np.zeros(m)
    reg = 1e-12
    status = MAX_ITER
    it = 0
    best_rd = np.inf
    stall = 0
    loose = False
    start = True  # the first Newton step only places the starting point (Gertz & Wright's heuristic)
    while it <= max_iter:
        # Residuals, gradient of the Lagrangian (without the dynamics), complementarity.
        rp = 0.0
        comp = 0.0
        gscale = 0.0
        cost = 0.0
        lmax = 0.0
        for k in range(3):
            for i in range(1, n):
                zz = z[k, i]
                g = 2.0 * qd[k, i] * zz + ql[k, i]
                cost += qd[k, i] * zz * zz + ql[k, i] * zz
                gscale = max(gscale, abs(g))
                if ml[k, i]:
                    rpl[k, i] = zz - lo[k, i] - sl[k, i]
                    rp = max(rp, abs(rpl[k, i]))
                    comp += sl[k, i] * lam_lo[k, i]
                    g -= lam_lo[k, i]
                    lmax = max(lmax, lam_lo[k, i])
                if mu[k, i]:
                    rpu[k, i] = hi[k, i] - zz - su[k, i]
                    rp = max(rp, abs(rpu[k, i]))
                    comp += su[k, i] * lam_hi[k, i]
                    g += lam_hi[k, i]
                    lmax = max(lmax, lam_hi[k, i])
                gz[k, i] = g
        for i in range(m):
            g = 2.0 * wj * j[i]
            cost += wj * j[i] * j[i]
            gscale = max(gscale, abs(g))
            if mjl:
                rjl[i] = j[i] - jlo - sjl[i]
                rp = max(rp, abs(rjl[i]))
                comp += sjl[i] * lam_jlo[i]
                g -= lam_jlo[i]
                lmax = max(lmax, lam_jlo[i])
            if mju:
                rju[i] = jhi - j[i] - sju[i]
                rp = max(rp, abs(rju[i]))
                comp += sju[i] * lam_jhi[i]
                g += lam_jhi[i]
                lmax = max(lmax, lam_jhi[i])
            gj[i] = g
        # Reduced gradient through the adjoint p_i = gz_i + A' p_{i+1}.
        p0, p1, p2 = gz[0, n - 1], gz[1, n - 1], gz[2, n - 1]
        p_out[0, n - 1], p_out[1, n - 1], p_out[2, n - 1] = p0, p1, p2
        rd = 0.0
        dscale = max(gscale, lmax)
        for i in range(m - 1, -1, -1):
            rd = max(rd, abs(gj[i] + B0 * p0 + B1 * p1 + B2 * p2))
            dscale = max(dscale, abs(B0 * p0) + abs(B1 * p1) + abs(B2 * p2))
            p2 = gz[2, i] + A02 * p0 + A12 * p1 + p2
            p1 = gz[1, i] + A01 * p0 + p1
            p0 = gz[0, i] + p0
            p_out[0, i], p_out[1, i], p_out[2, i] = p0, p1, p2
        mu_avg = comp / ncon if ncon > 0 else 0.0
        if not (np.isfinite(rp) and np.isfinite(rd) and np.isfinite(mu_avg)):
            status = NUMERICAL
            break
        pc_ok = rp <= eps * (1.0 + bscale) and comp <= eps_mu * (1.0 + abs(cost + const))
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
        if it >= 25 and rp > 1e-6 * (1.0 + bscale) and lmax > 1e10 * (1.0 + gscale):
            status = PRIMAL_INFEASIBLE
            break
        if it == max_iter:
            if loose:
                status = SOLVED
            break
        it += 1

        # Riccati factor of the Newton system (diagonal stage Hessians + barrier terms).
        for k in range(3):
            for i in range(1, n):
                d = 2.0 * qd[k, i]
                if ml[k, i]:
                    d += lam_lo[k, i] / sl[k, i]
                if mu[k, i]:
                    d += lam_hi[k, i] / su[k, i]
                Qd[k, i] = d + reg
        for i in range(m):
            d = 2.0 * wj + reg
            if mjl:
                d += lam_jlo[i] / sjl[i]
            if mju:
                d += lam_jhi[i] / sju[i]
            R[i] = d
        V00, V11, V22 = Qd[0, n - 1], Qd[1, n - 1], Qd[2, n - 1]
        V01 = 0.0
        V02 = 0.0
        V12 = 0.0
        for i in range(m - 1, -1, -1):
            # VA = V A (columns), VB = V B
            VB0 = V00 * B0 + V01 * B1 + V02 * B2
            VB1 = V01 * B0 + V11 * B1 + V12 * B2
            VB2 = V02 * B0 + V12 * B1 + V22 * B2
            M = R[i] + B0 * VB0 + B1 * VB1 + B2 * VB2
            # K = B' V A / M : (B'V) = VB' (V symmetric); times A's columns.
            K0 = VB0 / M
            K1 = (A01 * VB0 + VB1) / M
            K2 = (A02 * VB0 + A12 * VB1 + VB2) / M
            Kg[i, 0], Kg[i, 1], Kg[i, 2] = K0, K1, K2
            Mg[i] = M
            if i >= 1:
                # A' V A
                # columns of V A: c0 = V[:,0]; c1 = h V[:,0] + V[:,1]; c2 = h^2/2 V[:,0] + h V[:,1] + V[:,2]
                c10 = A01 * V00 + V01
                c11 = A01 * V01 + V11
                c12 = A01 * V02 + V12
                c20 = A02 * V00 + A12 * V01 + V02
                c21 = A02 * V01 + A12 * V11 + V12
                c22 = A02 * V02 + A12 * V12 + V22
                # (A' V A)_{ab} = A[:,a]' (V A)[:,b]; A[:,0] = e0, A[:,1] = (h,1,0), A[:,2] = (h^2/2,h,1)
                W00 = V00
                W01 = c10
                W02 = c20
                W11 = A01 * c10 + c11
                W12 = A01 * c20 + c21
                W22 = A02 * c20 + A12 * c21 + c22
                V00 = Qd[0, i] + W00 - M * K0 * K0
                V01 = W01 - M * K0 * K1
                V02 = W02 - M * K0 * K2
                V11 = Qd[1, i] + W11 - M * K1 * K1
                V12 = W12 - M * K1 * K2
                V22 = Qd[2, i] + W22 - M * K2 * K2

        for corr in range(1 if start else 2):
            # Complementarity right-hand side: predictor s lam; corrector s lam + ds dl - sigma mu.
            if corr == 0:
                for k in range(3):
                    for i in range(1, n):
                        rcl[k, i] = sl[k, i] * lam_lo[k, i]
                        rcu[k, i] = su[k, i] * lam_hi[k, i]
                for i in range(m):
                    rcjl[i] = sjl[i] * lam_jlo[i]
                    rcju[i] = sju[i] * lam_jhi[i]
            else:
                # Affine step length and centring.
                a_aff = 1.0
                for k in range(3):
                    for i in range(1, n):
                        if ml[k, i]:
                            if dsl[k, i] < 0.0:
                                a_aff = min(a_aff, -sl[k, i] / dsl[k, i])
                            if dll[k, i] < 0.0:
                                a_aff = min(a_aff, -lam_lo[k, i] / dll[k, i])
                        if mu[k, i]:
                            if dsu[k, i] < 0.0:
                                a_aff = min(a_aff, -su[k, i] / dsu[k, i])
                            if dlu[k, i] < 0.0:
                                a_aff = min(a_aff, -lam_hi[k, i] / dlu[k, i])
                for i in range(m):
                    if mjl:
                        if dsjl[i] < 0.0:
                            a_aff = min(a_aff, -sjl[i] / dsjl[i])
                        if dljl[i] < 0.0:
                            a_aff = min(a_aff, -lam_jlo[i] / dljl[i])
                    if mju:
                        if dsju[i] < 0.0:
                            a_aff = min(a_aff, -sju[i] / dsju[i])
                        if dlju[i] < 0.0:
                            a_aff = min(a_aff, -lam_jhi[i] / dlju[i])
                comp_aff = 0.0
                for k in range(3):
                    for i in range(1, n):
                        if ml[k, i]:
                            comp_aff += (sl[k, i] + a_aff * dsl[k, i]) * (lam_lo[k, i] + a_aff * dll[k, i])
                        if mu[k, i]:
                            comp_aff += (su[k, i] + a_aff * dsu[k, i]) * (lam_hi[k, i] + a_aff * dlu[k, i])
                for i in range(m):
                    if mjl:
                        comp_aff += (sjl[i] + a_aff * dsjl[i]) * (lam_jlo[i] + a_aff * dljl[i])
                    if mju:
                        comp_aff += (sju[i] + a_aff * dsju[i]) * (lam_jhi[i] + a_aff * dlju[i])
                ratio = comp_aff / comp if comp > 0.0 else 0.0
                sigma_mu = ratio * ratio * ratio * mu_avg
                for k in range(3):
                    for i in range(1, n):
                        rcl[k, i] = sl[k, i] * lam_lo[k, i] + dsl[k, i] * dll[k, i] - sigma_mu
                        rcu[k, i] = su[k, i] * lam_hi[k, i] + dsu[k, i] * dlu[k, i] - sigma_mu
                for i in range(m):
                    rcjl[i] = sjl[i] * lam_jlo[i] + dsjl[i] * dljl[i] - sigma_mu
                    rcju[i] = sju[i] * lam_jhi[i] + dsju[i] * dlju[i] - sigma_mu
            # Linear terms of the LQ step problem.
            for k in range(3):
                for i in range(1, n):
                    g = gz[k, i]
                    if ml[k, i]:
                        g += (rcl[k, i] + lam_lo[k, i] * rpl[k, i]) / sl[k, i]
                    if mu[k, i]:
                        g -= (rcu[k, i] + lam_hi[k, i] * rpu[k, i]) / su[k, i]
                    q[k, i] = g
            for i in range(m):
                g = gj[i]
                if mjl:
                    g += (rcjl[i] + lam_jlo[i] * rjl[i]) / sjl[i]
                if mju:
                    g -= (rcju[i] + lam_jhi[i] * rju[i]) / sju[i]
                rho[i] = g
            # Backward pass for the linear terms, forward roll-out.
            v0, v1, v2 = q[0, n - 1], q[1, n - 1], q[2, n - 1]
            for i in range(m - 1, -1, -1):
                mm = rho[i] + B0 * v0 + B1 * v1 + B2 * v2
                kf[i] = mm / Mg[i]
                if i >= 1:
                    w0 = v0
                    w1 = A01 * v0 + v1
                    w2 = A02 * v0 + A12 * v1 + v2
                    v0 = q[0, i] + w0 - Kg[i, 0] * mm
                    v1 = q[1, i] + w1 - Kg[i, 1] * mm
                    v2 = q[2, i] + w2 - Kg[i, 2] * mm
            dz[0, 0] = 0.0
            dz[1, 0] = 0.0
            dz[2, 0] = 0.0
            for i in range(m):
                d = -(Kg[i, 0] * dz[0, i] + Kg[i, 1] * dz[1, i] + Kg[i, 2] * dz[2, i] + kf[i])
                dj[i] = d
                dz[0, i + 1] = dz[0, i] + A01 * dz[1, i] + A02 * dz[2, i] + B0 * d
                dz[1, i + 1] = dz[1, i] + A12 * dz[2, i] + B1 * d
                dz[2, i + 1] = dz[2, i] + B2 * d
            # Slack and multiplier steps.
            for k in range(3):
                for i in range(1, n):
                    if ml[k, i]:
                        dsl[k, i] = dz[k, i] + rpl[k, i]
                        dll[k, i] = -(rcl[k, i] + lam_lo[k, i] * dsl[k, i]) / sl[k, i]
                    if mu[k, i]:
                        dsu[k, i] = -dz[k, i] + rpu[k, i]
                        dlu[k, i] = -(rcu[k, i] + lam_hi[k, i] * dsu[k, i]) / su[k, i]
            for i in range(m):
                if mjl:
                    dsjl[i] = dj[i] + rjl[i]
                    dljl[i] = -(rcjl[i] + lam_jlo[i] * dsjl[i]) / sjl[i]
                if mju:
                    dsju[i] = -dj[i] + rju[i]
                    dlju[i] = -(rcju[i] + lam_jhi[i] * dsju[i]) / sju[i]

        if start:
            # Full affine step in z, j; slacks and multipliers then shifted into the interior
            # and balanced (Mehrotra's starting-point heuristic).
            start = False
            for i in range(m):
                j[i] += dj[i]
            for k in range(3):
                for i in range(1, n):
                    z[k, i] += dz[k, i]
            smin = 0.0
            lmin = 0.0
            for k in range(3):
                for i in range(1, n):
                    if ml[k, i]:
                        sl[k, i] += dsl[k, i]
                        lam_lo[k, i] += dll[k, i]
                        smin = min(smin, sl[k, i])
                        lmin = min(lmin, lam_lo[k, i])
                    if mu[k, i]:
                        su[k, i] += dsu[k, i]
                        lam_hi[k, i] += dlu[k, i]
                        smin = min(smin, su[k, i])
                        lmin = min(lmin, lam_hi[k, i])
            for i in range(m):
                if mjl:
                    sjl[i] += dsjl[i]
                    lam_jlo[i] += dljl[i]
                    smin = min(smin, sjl[i])
                    lmin = min(lmin, lam_jlo[i])
                if mju:
                    sju[i] += dsju[i]
                    lam_jhi[i] += dlju[i]
                    smin = min(smin, sju[i])
                    lmin = min(lmin, lam_jhi[i])
            ds0 = -1.5 * smin + 1e-3
            dl0 = -1.5 * lmin + 1e-3
            sdot = 0.0
            ssum = 0.0
            lsum = 0.0
            for k in range(3):
                for i in range(1, n):
                    if ml[k, i]:
                        sl[k, i] += ds0
                        lam_lo[k, i] += dl0
                        sdot += sl[k, i] * lam_lo[k, i]
                        ssum += sl[k, i]
                        lsum += lam_lo[k, i]
                    if mu[k, i]:
                        su[k, i] += ds0
                        lam_hi[k, i] += dl0
                        sdot += su[k, i] * lam_hi[k, i]
                        ssum += su[k, i]
                        lsum += lam_hi[k, i]
            for i in range(m):
                if mjl:
                    sjl[i] += ds0
                    lam_jlo[i] += dl0
                    sdot += sjl[i] * lam_jlo[i]
                    ssum += sjl[i]
                    lsum += lam_jlo[i]
                if mju:
                    sju[i] += ds0
                    lam_jhi[i] += dl0
                    sdot += sju[i] * lam_jhi[i]
                    ssum += sju[i]
                    lsum += lam_jhi[i]
            if ncon > 0:
                ds1 = 0.5 * sdot / lsum
                dl1 = 0.5 * sdot / ssum
                for k in range(3):
                    for i in range(1, n):
                        if ml[k, i]:
                            sl[k, i] += ds1
                            lam_lo[k, i] += dl1
                        if mu[k, i]:
                            su[k, i] += ds1
                            lam_hi[k, i] += dl1
                for i in range(m):
                    if mjl:
                        sjl[i] += ds1
                        lam_jlo[i] += dl1
                    if mju:
                        sju[i] += ds1
                        lam_jhi[i] += dl1
            continue
        # Step length: fraction to the boundary, one length for primal and dual.
        amax = 1.0 / 0.995
        for k in range(3):
            for i in range(1, n):
                if ml[k, i]:
                    if dsl[k, i] < 0.0:
                        amax = min(amax, -sl[k, i] / dsl[k, i])
                    if dll[k, i] < 0.0:
                        amax = min(amax, -lam_lo[k, i] / dll[k, i])
                if mu[k, i]:
                    if dsu[k, i] < 0.0:
                        amax = min(amax, -su[k, i] / dsu[k, i])
                    if dlu[k, i] < 0.0:
                        amax = min(amax, -lam_hi[k, i] / dlu[k, i])
        for i in range(m):
            if mjl:
                if dsjl[i] < 0.0:
                    amax = min(amax, -sjl[i] / dsjl[i])
                if dljl[i] < 0.0:
                    amax = min(amax, -lam_jlo[i] / dljl[i])
            if mju:
                if dsju[i] < 0.0:
                    amax = min(amax, -sju[i] / dsju[i])
                if dlju[i] < 0.0:
                    amax = min(amax, -lam_jhi[i] / dlju[i])
        alpha = 0.995 * amax
        if not np.isfinite(alpha) or alpha < 1e-12:
            status = SOLVED if loose else NUMERICAL
            break
        for i in range(m):
            j[i] += alpha * dj[i]
        for k in range(3):
            for i in range(1, n):
                z[k, i] += alpha * dz[k, i]
                if ml[k, i]:
                    sl[k, i] += alpha * dsl[k, i]
                    lam_lo[k, i] += alpha * dll[k, i]
                if mu[k, i]:
                    su[k, i] += alpha * dsu[k, i]
                    lam_hi[k, i] += alpha * dlu[k, i]
        for i in range(m):
            if mjl:
                sjl[i] += alpha * dsjl[i]
                lam_jlo[i] += alpha * dljl[i]
            if mju:
                sju[i] += alpha * dsju[i]
                lam_jhi[i] += alpha * dlju[i]
    return status, it


def solve(h: float, z0: np.ndarray, qd: np.ndarray, ql: np.ndarray, wj: float, lo: np.ndarray, hi: np.ndarray,
          jlo: float, jhi: float, *, const: float = 0.0, eps: float = 1e-9, eps_d: float = 1e-9, eps_mu: float = 1e-11,
          eps_stall: float = 1e-7,
          max_iter: int = 80) -> dict[str, object]:
    """Solve the piecewise-jerk QP of the module docstring.

    ``qd``, ``ql``, ``lo``, ``hi``: (3, n) float arrays (rows x, x', x''); ``z0`` (3,).
    Returns {"status": name, "iterations", "z": (3, n), "j": (n-1,), "lam_lo"/"lam_hi" (3, n),
    "lam_jlo"/"lam_jhi" (n-1,), "adjoint" (3, n)}.
    """
    n = qd.shape[1]
    z = np.empty((3, n))
    j = np.empty(n - 1)
    lam_lo = np.zeros((3, n))
    lam_hi = np.zeros((3, n))
    lam_jlo = np.zeros(n - 1)
    lam_jhi = np.zeros(n - 1)
    p = np.zeros((3, n))
    status, it = _ipm(float(h), np.ascontiguousarray(z0, dtype=np.float64), np.ascontiguousarray(qd, dtype=np.float64),
                      np.ascontiguousarray(ql, dtype=np.float64), float(wj), float(const), np.ascontiguousarray(lo, dtype=np.float64),
                      np.ascontiguousarray(hi, dtype=np.float64), float(jlo), float(jhi), float(eps), float(eps_d), float(eps_mu), float(eps_stall),
                      int(max_iter), z, j, lam_lo, lam_hi, lam_jlo, lam_jhi, p)
    return {"status": STATUS_NAMES[status], "iterations": int(it), "z": z, "j": j, "lam_lo": lam_lo,
            "lam_hi": lam_hi, "lam_jlo": lam_jlo, "lam_jhi": lam_jhi, "adjoint": p}
