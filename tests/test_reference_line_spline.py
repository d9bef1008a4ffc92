"""The reference line's natural cubic spline (`planner.reference_line.natural_cubic_coefficients`)
against scipy's `CubicSpline(bc_type="natural")`, whose numbers it reproduces without importing
`scipy.interpolate`, and against the spline's defining properties."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from planner.reference_line import natural_cubic_coefficients


def _knots(rng: np.random.Generator, n: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.cumsum(rng.uniform(0.2, 3.0, n))
    y = rng.normal(0.0, 50.0, (n, d))
    return x, y


@pytest.mark.parametrize("n", [2, 3, 4, 7, 50, 2000])
@pytest.mark.parametrize("d", [1, 2])
def test_the_coefficients_are_scipys(n, d):
    x, y = _knots(np.random.default_rng(n * 10 + d), n, d)
    ours = natural_cubic_coefficients(x, y)
    ref = CubicSpline(x, y, axis=0, bc_type="natural").c
    assert ours.shape == ref.shape == (4, n - 1, d)
    np.testing.assert_allclose(ours, ref, rtol=1e-13, atol=1e-9)


def test_bit_identical_on_a_route_like_polyline():
    """Evenly spaced stations (as the reference line resamples them) along a curving road."""
    s = np.arange(0.0, 5000.0, 1.0)
    pts = np.column_stack([s + 30.0 * np.sin(s / 400.0), 200.0 * np.cos(s / 900.0)])
    ours = natural_cubic_coefficients(s, pts)
    ref = CubicSpline(s, pts, axis=0, bc_type="natural").c
    np.testing.assert_array_equal(ours, ref)


def test_interpolating_c2_and_natural():
    x, y = _knots(np.random.default_rng(3), 12, 2)
    c = natural_cubic_coefficients(x, y)
    h = np.diff(x)[:, None]
    p_end = ((c[0] * h + c[1]) * h + c[2]) * h + c[3]  # each piece at its right knot
    d1_end = (3 * c[0] * h + 2 * c[1]) * h + c[2]
    d2_end = 6 * c[0] * h + 2 * c[1]
    np.testing.assert_allclose(c[3], y[:-1])  # through every knot
    np.testing.assert_allclose(p_end, y[1:], atol=1e-9)
    np.testing.assert_allclose(d1_end[:-1], c[2][1:], atol=1e-9)  # C1
    np.testing.assert_allclose(d2_end[:-1], 2 * c[1][1:], atol=1e-8)  # C2
    np.testing.assert_allclose(2 * c[1][0], 0.0, atol=1e-12)  # y'' = 0 at the start
    np.testing.assert_allclose(d2_end[-1], 0.0, atol=1e-8)  # and at the end


def test_two_knots_give_the_straight_line():
    c = natural_cubic_coefficients(np.array([0.0, 4.0]), np.array([[1.0, 2.0], [9.0, -2.0]]))
    np.testing.assert_allclose(c[:, 0], [[0.0, 0.0], [0.0, 0.0], [2.0, -1.0], [1.0, 2.0]], atol=1e-15)
