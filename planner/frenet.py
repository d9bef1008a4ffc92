"""Frenet <-> Cartesian state conversions (vectorised), the formulas of Werling et al. / Apollo's
``cartesian_frenet_conversion``. Pure math over arrays: the reference point values (heading
``theta_r``, curvature ``kappa_r``, its derivative ``dkappa_r``) come from a reference line.

Notation: ``l`` lateral offset (left +), ``dl = dl/ds``, ``ddl = d2l/ds2``; ``dtheta`` is the
heading of the path relative to the reference heading.
"""

from __future__ import annotations

import numpy as np

__all__ = ["frenet_to_cartesian_state", "cartesian_to_frenet_state", "normalize_angle"]


def normalize_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def frenet_to_cartesian_state(theta_r: np.ndarray, kappa_r: np.ndarray, dkappa_r: np.ndarray,
                              l: np.ndarray, dl: np.ndarray, ddl: np.ndarray
                              ) -> tuple[np.ndarray, np.ndarray]:
    """Heading and curvature of a path given in Frenet form (l(s), l', l'') over the reference.

    theta = theta_r + atan2(l', 1 - kappa_r l)
    kappa = ((l'' + (dkappa_r l + kappa_r l') tan(dtheta)) cos^2(dtheta) / (1 - kappa_r l) + kappa_r)
            * cos(dtheta) / (1 - kappa_r l)
    """
    l, dl, ddl = (np.asarray(v, dtype=float) for v in (l, dl, ddl))
    one_minus = 1.0 - kappa_r * l
    dtheta = np.arctan2(dl, one_minus)
    cos_d = np.cos(dtheta)
    tan_d = np.tan(dtheta)
    kappa = ((ddl + (dkappa_r * l + kappa_r * dl) * tan_d) * cos_d * cos_d / one_minus + kappa_r) * cos_d / one_minus
    return normalize_angle(theta_r + dtheta), kappa


def cartesian_to_frenet_state(theta_r: np.ndarray, kappa_r: np.ndarray, dkappa_r: np.ndarray,
                              l: np.ndarray, theta: np.ndarray, kappa: np.ndarray
                              ) -> tuple[np.ndarray, np.ndarray]:
    """(l', l'') of a Cartesian pose with heading ``theta`` and curvature ``kappa`` at lateral offset
    ``l`` from a reference point (theta_r, kappa_r, dkappa_r). Inverse of
    :func:`frenet_to_cartesian_state` for |dtheta| < pi/2.

    l'  = (1 - kappa_r l) tan(dtheta)
    l'' = -(dkappa_r l + kappa_r l') tan(dtheta)
          + (1 - kappa_r l) / cos^2(dtheta) * (kappa (1 - kappa_r l) / cos(dtheta) - kappa_r)
    """
    l = np.asarray(l, dtype=float)
    one_minus = 1.0 - kappa_r * l
    dtheta = normalize_angle(np.asarray(theta, dtype=float) - theta_r)
    tan_d = np.tan(dtheta)
    cos_d = np.cos(dtheta)
    dl = one_minus * tan_d
    ddl = (-(dkappa_r * l + kappa_r * dl) * tan_d
           + one_minus / (cos_d * cos_d) * (np.asarray(kappa, dtype=float) * one_minus / cos_d - kappa_r))
    return dl, ddl
