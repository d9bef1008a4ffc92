"""The oracle's grid: the position lattice, the per-lattice-point limits and the step tables.

With a time step ``dt`` and a speed quantum ``dv``, a constant-acceleration step between grid
speeds ``j0 dv`` and ``j1 dv`` covers ``q (j0 + j1)`` with ``q = dt dv / 2``. The first step
starts from the log's (off-grid) speed ``v0`` at station ``s0``, so lattice point ``p`` is
station ``origin + q p`` with ``origin = s0 + dt v0 / 2`` (`Lattice`). Everything the kernel
needs per lattice point (speed cap over a step's reach, grade, time-to-go bound) and per step
(energy, acceleration cap) is tabulated here, the energy with `planner.energy.power_split` on
``n_sub`` sub-steps per step: the rule the metrics apply to a 10 Hz trace, so the DP minimises
what the metrics will measure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.energy import power_split, resist_force
from planner.vehicle import Vehicle


@dataclass(frozen=True)
class Lattice:
    """Grid geometry: ``dt`` (s), ``dv`` (m/s), ``q`` (m), ``origin`` (station of p = 0),
    ``p_end`` (last lattice point at or before the target station ``s_end``), ``J`` speeds."""

    dt: float
    dv: float
    q: float
    origin: float
    s_end: float
    p_end: int
    J: int

    def station(self, p: np.ndarray | int) -> np.ndarray:
        """Station (m) of lattice points ``p``."""
        return self.origin + self.q * np.asarray(p, float)

    def units(self, s: np.ndarray | float) -> np.ndarray:
        """Stations ``s`` in lattice units (float)."""
        return (np.asarray(s, float) - self.origin) / self.q


def make_lattice(s0: float, v0: float, s_end: float, dt: float, dv: float, v_top: float) -> Lattice:
    """The lattice from (s0, v0) to ``s_end`` for speeds up to ``v_top``."""
    q = 0.5 * dt * dv
    origin = s0 + 0.5 * dt * max(v0, 0.0)
    p_end = int(math.floor((s_end - origin) / q + 1e-9))
    J = int(math.floor(v_top / dv + 1e-9)) + 1
    return Lattice(dt=dt, dv=dv, q=q, origin=origin, s_end=s_end, p_end=p_end, J=J)


def step_caps(cap: np.ndarray, J: int) -> np.ndarray:
    """``out[p]``: highest speed index a step starting at lattice point p may reach: the speed
    cap must hold over the step's whole reach, at most ``dt v_j = 2 j q`` (``cap`` sampled on
    the lattice from p = 0, at least ``len(out) + 2 J`` samples; speeds in quanta)."""
    n = cap.size - 2 * J
    run = cap[:n].copy()
    out = np.zeros(n, np.int32)
    alive = run >= 0.0
    for j in range(1, J):
        run = np.minimum(run, np.minimum(cap[2 * j - 1:2 * j - 1 + n], cap[2 * j:2 * j + n]))
        alive &= run >= j - 1e-9
        out += alive
    return out


def latest_times(cap_mps: np.ndarray, q: float, t_end: float, walls: list[tuple[float, np.ndarray, np.ndarray]]
                 ) -> np.ndarray:
    """``out[p]``: the latest time at which lattice point p can be passed and the last point
    still reached by ``t_end``: driving every lattice interval at the higher of its two end caps
    (so never later than any real profile), and crossing each stop line outside its red phases.
    ``walls``: (position in lattice units, red starts, red ends) per stop line, times as
    ``t_end``. A latest crossing time inside a red phase moves to that phase's start: a real
    profile must have crossed before the red began. inf everywhere when ``t_end`` is inf."""
    n = cap_mps.size
    if not np.isfinite(t_end):
        return np.full(n, np.inf)
    hi = np.maximum(cap_mps[1:], cap_mps[:-1])
    with np.errstate(divide="ignore"):
        step = np.where(hi > 0, q / np.where(hi > 0, hi, 1.0), np.inf)  # time over [p, p + 1]
    out = np.empty(n)
    t, cur = float(t_end), n - 1
    for w, red_from, red_to in sorted(walls, key=lambda x: -x[0]):
        if not 0.0 < w <= cur:
            continue
        iw = int(math.ceil(w - 1e-9))  # first lattice point at or past the line
        out[iw:cur + 1] = t - np.concatenate([np.cumsum(step[iw:cur][::-1])[::-1], [0.0]])
        frac = (iw - w) * step[iw - 1]  # from the line to lattice point iw
        t_w = out[iw] - frac
        inside = (red_from <= t_w) & (red_to > t_w)
        if inside.any():
            t_w = float(np.min(red_from[inside]))
        below = iw - 1
        t = t_w - (w - below) * step[below]
        cur = below
    out[:cur + 1] = t - np.concatenate([np.cumsum(step[:cur][::-1])[::-1], [0.0]])
    return out


@dataclass(frozen=True)
class StepTables:
    """``energy[g, j0, d - d_min]``: battery J of a step from speed index j0 by d quanta on
    grade bin g (inf where the step leaves the grid); ``d_cap[g, j1]``: largest d reaching j1
    within the acceleration and traction-power limits. Grade bin g is grade ``g_lo + g g_q``."""

    energy: np.ndarray
    d_cap: np.ndarray
    d_min: int
    g_lo: float
    g_q: float


def accel_cap(v: np.ndarray, grade: np.ndarray, vehicle: Vehicle) -> np.ndarray:
    """Highest acceleration (m/s^2) that ends a step at speed ``v``: ``max_accel_mps2`` and the
    motor's wheel power ``(m a + F_resist(v)) v <= motor_power_w * drivetrain_efficiency``
    (checked at the step's end speed, the highest of the step)."""
    v = np.asarray(v, float)
    p_wheel = vehicle.motor_power_w * vehicle.drivetrain_efficiency
    with np.errstate(divide="ignore", invalid="ignore"):
        a_pow = (p_wheel / np.where(v > 1e-3, v, 1.0) - resist_force(v, grade, vehicle)) / vehicle.mass_kg
    return np.where(v > 1e-3, np.minimum(vehicle.max_accel_mps2, a_pow), vehicle.max_accel_mps2)


def step_energy(v0: np.ndarray, a: np.ndarray, grade: np.ndarray, dt: float, n_sub: int,
                vehicle: Vehicle) -> np.ndarray:
    """Battery energy (J) of constant-acceleration steps from ``v0`` at ``a`` for ``dt`` on
    ``grade``, as the metrics integrate a trace sampled ``n_sub`` times per step (mean speed of
    each sub-step, `power_split`)."""
    h = dt / n_sub
    v0, a, grade = np.broadcast_arrays(np.asarray(v0, float), np.asarray(a, float),
                                       np.asarray(grade, float))
    total = np.zeros(v0.shape)
    for i in range(n_sub):
        vm = v0 + a * (i + 0.5) * h
        total += power_split(np.maximum(vm, 0.0), a, grade, vehicle).battery_w * h
    return total


def step_tables(J: int, dt: float, dv: float, grades: np.ndarray, g_q: float, n_sub: int,
                vehicle: Vehicle) -> StepTables:
    """`StepTables` for the grid and the grade range of ``grades``."""
    g_min, g_max = float(np.min(grades)), float(np.max(grades))
    g_lo = math.floor(g_min / g_q) * g_q
    n_g = int(round((math.ceil(g_max / g_q) * g_q - g_lo) / g_q)) + 1
    d_min = -int(math.floor(vehicle.max_decel_mps2 * dt / dv + 1e-9))
    d_max = int(math.floor(vehicle.max_accel_mps2 * dt / dv + 1e-9))
    d = np.arange(d_min, d_max + 1)
    j0 = np.arange(J)[:, None]
    j1 = j0 + d[None, :]
    valid = (j1 >= 0) & (j1 < J)
    a = d[None, :] * dv / dt + 0.0 * j0
    energy = np.full((n_g, J, d.size), np.inf)
    d_cap = np.zeros((n_g, J), np.int32)
    v1 = np.arange(J) * dv
    for g in range(n_g):
        gr = g_lo + g * g_q
        e = step_energy(j0 * dv + 0.0 * a, a, gr, dt, n_sub, vehicle)
        energy[g] = np.where(valid, e, np.inf)
        d_cap[g] = np.floor(accel_cap(v1, np.full(J, gr), vehicle) * dt / dv + 1e-9).astype(np.int32)
    return StepTables(energy=energy, d_cap=d_cap, d_min=d_min, g_lo=g_lo, g_q=g_q)
