"""Ego kinematics that third-party logs often lack: yaw from quaternions, speed from poses,
acceleration from speed (filtered), longitudinal acceleration from an IMU (gravity removed).

All functions take numpy arrays (time in seconds, SI units) and are independent of any log
format, so they can be tested against hand-computed values.

Filtering (documented in docs/third_party_logs.md):

- speed from poses: for each sample, the displacement between the poses ``SPEED_HALF_WINDOW_S``
  before and after it (linear interpolation of x, y in time) divided by the elapsed time, i.e. a
  central difference over a 0.5 s baseline. Pose jitter of sigma metres gives a speed noise of
  about sigma * sqrt(2) / 0.5 s; samples whose windowed displacement is below ``JITTER_M`` are
  set to exactly 0 so that a standing vehicle whose pose jitters reads as standing.
- acceleration from speed: the slope of a least-squares line through all speed samples within
  ``ACCEL_HALF_WINDOW_S`` of each sample (a first-order Savitzky-Golay derivative over a 1 s
  window). For a uniformly sampled signal this attenuates white noise by about
  ``sqrt(12 / (n^3 dt^2))`` and is exact for any speed trace that is linear over the window.
"""

from __future__ import annotations

import numpy as np

SPEED_HALF_WINDOW_S = 0.25
ACCEL_HALF_WINDOW_S = 0.5
JITTER_M = 0.05  # windowed displacement below this (over 0.5 s, i.e. < 0.1 m/s) counts as standing
GRAVITY = 9.80665


def yaw_from_quaternion(qx: np.ndarray | float, qy: np.ndarray | float, qz: np.ndarray | float,
                        qw: np.ndarray | float) -> np.ndarray:
    """Heading (rad, counter-clockwise from +x, in (-pi, pi]) of quaternions (x, y, z, w).

    The yaw of the ZYX (yaw-pitch-roll) decomposition; correct for any pitch and roll below 90
    degrees. The quaternion need not be normalised (the formula is scale-invariant). An all-zero
    quaternion (an unset field) is taken as the identity (yaw 0).
    """
    qx, qy, qz, qw = (np.asarray(q, dtype=float) for q in (qx, qy, qz, qw))
    num = 2.0 * (qw * qz + qx * qy)
    den = qw * qw + qx * qx - qy * qy - qz * qz
    return np.arctan2(num, den) + 0.0  # + 0.0 turns -0.0 into 0.0


def rotate_to_body(qx: np.ndarray, qy: np.ndarray, qz: np.ndarray, qw: np.ndarray,
                   vec_world: np.ndarray) -> np.ndarray:
    """Express world-frame vectors (N, 3) in the body frame of orientations (x, y, z, w) (N,)."""
    q = np.stack([np.asarray(c, dtype=float) for c in (qw, qx, qy, qz)], axis=-1)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(n > 1e-12, q / np.where(n > 1e-12, n, 1.0), np.array([1.0, 0.0, 0.0, 0.0]))
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # Rotation matrix body -> world; its transpose maps world -> body.
    r = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)
    return np.einsum("...ji,...j->...i", r, np.asarray(vec_world, dtype=float))


def speed_from_poses(t: np.ndarray, x: np.ndarray, y: np.ndarray,
                     half_window_s: float = SPEED_HALF_WINDOW_S) -> np.ndarray:
    """Speed magnitude (m/s, >= 0) of a pose track, by a central difference over a time window.

    ``t`` must be strictly increasing. Near the ends the window is one-sided. Displacements below
    ``JITTER_M`` over the window read as 0 (a standing vehicle's pose jitter is not motion).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(t) < 2:
        return np.zeros(len(t))
    lo = np.clip(t - half_window_s, t[0], t[-1])
    hi = np.clip(t + half_window_s, t[0], t[-1])
    dx = np.interp(hi, t, x) - np.interp(lo, t, x)
    dy = np.interp(hi, t, y) - np.interp(lo, t, y)
    dt = hi - lo
    dist = np.hypot(dx, dy)
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.where(dt > 0, dist / np.where(dt > 0, dt, 1.0), 0.0)
    v[dist < JITTER_M * (dt / (2 * half_window_s))] = 0.0
    return v


def accel_from_speed(t: np.ndarray, v: np.ndarray,
                     half_window_s: float = ACCEL_HALF_WINDOW_S) -> np.ndarray:
    """Acceleration (m/s^2): least-squares slope of ``v`` over ``[t - w, t + w]`` per sample.

    Vectorised with cumulative sums (O(N)). Windows shrink at the ends; a window holding a single
    sample gives 0.
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float)
    n = len(t)
    if n < 2:
        return np.zeros(n)
    tc = t - t[0]  # conditioning: t^2 sums stay small
    lo = np.searchsorted(t, t - half_window_s - 1e-9, side="left")
    hi = np.searchsorted(t, t + half_window_s + 1e-9, side="right")

    def window_sum(a: np.ndarray) -> np.ndarray:
        c = np.concatenate([[0.0], np.cumsum(a)])
        return c[hi] - c[lo]

    # Sums about each window's own mean time to avoid cancellation.
    cnt = (hi - lo).astype(float)
    st, sv = window_sum(tc), window_sum(v)
    stt, stv = window_sum(tc * tc), window_sum(tc * v)
    sxx = stt - st * st / cnt
    sxy = stv - st * sv / cnt
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(sxx > 1e-12, sxy / np.where(sxx > 1e-12, sxx, 1.0), 0.0)
    return a


def longitudinal_accel_from_imu(ax: np.ndarray, ay: np.ndarray, az: np.ndarray,
                                orientation: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None
                                ) -> np.ndarray:
    """Longitudinal (body x) acceleration from IMU specific force, gravity removed.

    An accelerometer measures specific force f = a - g (g pointing down), so a vehicle at rest
    on a level road reads +9.81 on z, and on a grade theta it reads g sin(theta) on x. With the
    IMU orientation (x, y, z, w, world from body) the gravity reaction is rotated into the body
    frame and subtracted. Without it, use :func:`imu_bias_from_speed` to remove the offset.
    """
    f = np.stack([np.asarray(ax, float), np.asarray(ay, float), np.asarray(az, float)], -1)
    if orientation is None:
        return f[:, 0].copy()
    g_body = rotate_to_body(*orientation, np.tile([0.0, 0.0, GRAVITY], (len(f), 1)))
    return f[:, 0] - g_body[:, 0]


def imu_bias_from_speed(t_imu: np.ndarray, a_imu: np.ndarray, t_v: np.ndarray,
                        v: np.ndarray) -> float:
    """Constant offset of an IMU's x acceleration against the derivative of a speed signal.

    Used when the IMU gives no orientation: the median of (a_imu - dv/dt) absorbs the gravity
    component of a mounting pitch (and of a constant grade). Returns 0 without a speed signal.
    """
    if len(t_v) < 3 or len(t_imu) == 0:
        return 0.0
    dvdt = np.interp(t_imu, t_v, accel_from_speed(t_v, v))
    return float(np.median(np.asarray(a_imu, float) - dvdt))
