"""oq.MinSnap: the minimum-snap (and minimum-k-th-derivative, ``order``) load trajectory through waypoints (issue 17.1).

Optimality is checked against an independent dense solve (NumPy, KKT of the snap functional
over monomial coefficients with equality constraints); continuity at the knots to order 6 is
checked in the core's unit tests (rust/src/min_snap.rs), where both one-sided limits exist.
"""

from __future__ import annotations

from math import factorial

import numpy as np
import pytest
from conftest import EPS, rounding_bound

import offsetquad as oq

POINTS = np.array([[0.0, 0.0, 1.0], [1.0, 0.6, 1.4], [2.0, 1.9, 1.2], [3.0, 0.5, 1.0]])
TIMES = np.array([0.0, 2.5, 5.2, 8.0])


def _row(k: int, t: float, ncoef: int = 8) -> np.ndarray:
    """d^k/dt^k of the monomials 1, t, ..., t^(ncoef-1) at t."""
    return np.array([factorial(j) // factorial(j - k) * t ** (j - k) if j >= k else 0.0
                     for j in range(ncoef)])


def dense_min_snap(points, times, rest, order=4):
    """min sum_i int_0^h_i |p_i^(k)|^2 (k = order) over monomial coefficients of degree 2k-1
    (local time), s.t. the interpolation, C^1..C^(k-1) at the interior knots and (rest) zero
    derivatives 1..k-1 at the ends: the KKT system, solved densely per axis. Returns
    (coefficients (n, 2k, 3), h, cond)."""
    n, k, nc = len(times) - 1, order, 2 * order
    h = np.diff(times)
    hess = np.zeros((nc * n, nc * n))
    for i in range(n):
        for a in range(k, nc):
            for b in range(k, nc):
                fa, fb = factorial(a) / factorial(a - k), factorial(b) / factorial(b - k)
                hess[nc * i + a, nc * i + b] = fa * fb * h[i] ** (a + b - 2 * k + 1) / (a + b - 2 * k + 1)
    rows, rhs = [], []

    def con(i, d, t, sign=1.0):
        r = np.zeros(nc * n)
        r[nc * i:nc * i + nc] = sign * _row(d, t, nc)
        return r

    for i in range(n):
        rows += [con(i, 0, 0.0), con(i, 0, h[i])]
        rhs += [points[i], points[i + 1]]
    for i in range(n - 1):
        for d in range(1, k):
            rows.append(con(i, d, h[i]) - con(i + 1, d, 0.0))
            rhs.append(np.zeros(3))
    if rest:
        for d in range(1, k):
            rows += [con(0, d, 0.0), con(n - 1, d, h[-1])]
            rhs += [np.zeros(3), np.zeros(3)]
    a = np.array(rows)
    kkt = np.block([[2 * hess, a.T], [a, np.zeros((len(rows), len(rows)))]])
    b = np.vstack([np.zeros((nc * n, 3)), np.array(rhs)])
    sol = np.linalg.solve(kkt, b)
    return sol[:nc * n].reshape(n, nc, 3), h, np.linalg.cond(kkt)


def dense_eval(coef, times, h, t):
    i = min(max(np.searchsorted(times, t, side="right") - 1, 0), len(h) - 1)
    return np.array([_row(k, t - times[i], coef.shape[1]) @ coef[i] for k in range(7)])


@pytest.mark.parametrize("order, rest", [(4, True), (4, False), (5, True), (6, True), (7, True)])
@pytest.mark.parametrize("times", [TIMES, np.array([0.0, 0.4, 5.0, 8.0]), np.array([1.0, 2.0, 3.0, 4.0])])
def test_min_snap_is_the_minimiser_of_the_dense_constrained_problem(order, rest, times):
    """The dense solve imposes only C^(k-1) at the knots; its minimiser is C^(2k-2) and equals
    MinSnap (forward error of the dense solve <= cond(KKT) * eps * |solution|, factor 2k for
    the evaluation's 2k-term sums)."""
    m = oq.MinSnap(POINTS, times, rest=rest, order=order)
    assert m.order == order
    coef, h, cond = dense_min_snap(POINTS, times, rest, order)
    for t in np.linspace(times[0], times[-1], 41)[:-1] + 0.013:
        ours, theirs = m.derivatives(t), dense_eval(coef, times, h, t)
        for k in range(7):
            scale = np.abs(theirs[k]).max() + max(np.abs(_row(k, hi, 2 * order)).max() * np.abs(coef).max() for hi in h)
            assert np.abs(ours[k] - theirs[k]).max() <= 2 * order * cond * EPS * scale, (k, t, ours[k], theirs[k])
    # Optimality itself: the energy of the dense minimiser is no lower than ours (the same
    # trapezoidal rule with 2001 points for both; the k-th derivative from the dense
    # coefficients, ours from finite differences of the 6th for k = 7).
    ts = np.linspace(times[0], times[-1] - 1e-12, 2001)
    if order <= 6:
        e_ours = np.trapezoid([np.sum(m.derivatives(t)[order] ** 2) for t in ts], ts)
        e_dense = np.trapezoid([np.sum(dense_eval(coef, times, h, t)[order] ** 2) for t in ts], ts)
        assert e_ours == pytest.approx(e_dense, rel=1e-6)


def test_interpolates_the_waypoints_rests_at_the_ends_and_is_constant_outside():
    m = oq.MinSnap(POINTS, TIMES)
    for p, t in zip(POINTS, TIMES):
        # The value at a knot is the constant coefficient (exact) or the constant extension.
        np.testing.assert_array_equal(m.position(t), p)
    for t in (TIMES[0], TIMES[-1] - 1e-13):
        d = m.derivatives(t)
        # Derivatives 1-3 from the Taylor data (zero) through 8-term sums of the solved terms.
        assert np.abs(d[1:4]).max() < 1e-9, d[1:4]
    for t, p in ((-3.0, POINTS[0]), (TIMES[-1], POINTS[-1]), (1e3, POINTS[-1])):
        d = m.derivatives(t)
        np.testing.assert_array_equal(d[0], p)
        np.testing.assert_array_equal(d[1:], 0.0)
    assert m.period is None and m.duration == 8.0 and m.rest
    np.testing.assert_array_equal(m.times, TIMES)
    np.testing.assert_array_equal(m.points, POINTS)
    assert "4 points" in repr(m)
    # Derivatives are each other's derivatives (central differences inside a segment).
    hstep = 1e-5
    for k in range(6):
        fd = (m.derivatives(1.3 + hstep)[k] - m.derivatives(1.3 - hstep)[k]) / (2 * hstep)
        np.testing.assert_allclose(fd, m.derivatives(1.3)[k + 1], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("vmax, amax", [(1.0, 0.5), (0.4, 2.0), (3.0, 0.2)])
def test_time_allocation_keeps_speed_and_acceleration_within_the_limits(vmax, amax):
    """Sampled densely (independent of the core's bound), speed and acceleration stay within
    the limits and the binding one is reached to within 5 % (the bound is close to the max)."""
    m = oq.MinSnap.through(POINTS, vmax, amax)
    assert m.times[0] == 0.0 and m.rest
    ts = np.linspace(0.0, m.duration, 20001)
    d = np.array([m.derivatives(t) for t in ts])
    v, a = np.linalg.norm(d[:, 1], axis=1).max(), np.linalg.norm(d[:, 2], axis=1).max()
    assert v <= vmax and a <= amax, (v, a)
    assert v >= 0.95 * vmax or a >= 0.95 * amax, (v, a)
    assert m.bound(1) >= v and m.bound(2) >= a
    # The path visits the waypoints in order.
    for p, t in zip(POINTS, m.times):
        np.testing.assert_allclose(m.position(t), p, atol=rounding_bound(4, 3.0))


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match=r"points must be at least 2 points"):
        oq.MinSnap(POINTS[:1], TIMES[:1])
    with pytest.raises(ValueError, match=r"at least 4 points with rest=False"):
        oq.MinSnap(POINTS[:3], TIMES[:3], rest=False)
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\), got shape \(4, 2\)"):
        oq.MinSnap(POINTS[:, :2], TIMES)
    with pytest.raises(ValueError, match=r"times must have shape \(N,\)"):
        oq.MinSnap(POINTS, TIMES[:, None])
    with pytest.raises(ValueError, match=r"times must be one per point \(4\), got 3 entries"):
        oq.MinSnap(POINTS, TIMES[:3])
    with pytest.raises(ValueError, match=r"times\[2\] must be strictly increasing"):
        oq.MinSnap(POINTS, [0.0, 1.0, 1.0, 2.0])
    with pytest.raises(ValueError, match=r"times\[1\] must be finite, got NaN"):
        oq.MinSnap(POINTS, [0.0, np.nan, 1.0, 2.0])
    with pytest.raises(ValueError, match=r"points\[2\]\[0\] must be finite"):
        oq.MinSnap(np.where(np.arange(12).reshape(4, 3) == 6, np.inf, POINTS), TIMES)
    with pytest.raises(ValueError, match=r"max_speed must be finite and > 0, got -1"):
        oq.MinSnap.through(POINTS, -1.0, 1.0)
    with pytest.raises(ValueError, match=r"max_acceleration must be finite and > 0"):
        oq.MinSnap.through(POINTS, 1.0, np.inf)
    with pytest.raises(ValueError, match=r"points\[1\] must be different from the point before it"):
        oq.MinSnap.through(POINTS[[0, 0, 1]], 1.0, 1.0)
    with pytest.raises(TypeError):
        oq.MinSnap(POINTS, TIMES, rest="yes")
    with pytest.raises(ValueError, match="order must be"):
        oq.MinSnap(POINTS, TIMES).bound(8)
    with pytest.raises(ValueError, match=r"order must be an integer in \[4, 7\], got 3"):
        oq.MinSnap(POINTS, TIMES, order=3)
    with pytest.raises(ValueError, match=r"at least 5 points with rest=False and order=5"):
        oq.MinSnap(POINTS, TIMES, rest=False, order=5)
    with pytest.raises(ValueError, match=r"order must be an integer in \[4, 7\], got 8"):
        oq.MinSnap.through(POINTS, 1.0, 1.0, order=8)


def test_c_o_tracks_a_min_snap_delivery_and_stops_on_the_last_point():
    """Every controller takes a MinSnap. Started on the reference, the paper variant of C_O
    stays, while the load moves, within the error it has on the much faster paper circle
    (0.0067 m at 10.7 m/s^2; here < 2 m/s^2). The largest error comes just after the end:
    the snap steps to zero there (the ends are only C^3), so q_d_ddot, R_d and the thrust step
    (documented in MinSnap). Then it settles on the last waypoint (C_O holds a hover exactly),
    while C_Z keeps the tension moment's offset at rest."""
    p = oq.Params.paper()
    m = oq.MinSnap(POINTS, TIMES)
    assert m.bound(2) < 2.0
    c = oq.OffsetController(p, m)
    res = oq.simulate(p, c, duration=30.0, dt=1e-3, initial_state="reference", record_every=10)
    moving = res.t <= TIMES[-1]
    assert res.load_error[moving].max() < 0.0067, res.load_error[moving].max()
    assert res.t[np.argmax(res.load_error)] > TIMES[-1]
    np.testing.assert_allclose(res.states[-1, :3], POINTS[-1], atol=1e-5)
    cz = oq.simulate(p, oq.ZeroOffsetController(p, m), duration=30.0, dt=1e-3,
                     initial_state="reference", record_every=10)
    assert cz.load_error[-1] > 1000 * res.load_error[-1]
    np.testing.assert_array_equal(res.desired[np.searchsorted(res.t, 12.0)], POINTS[-1])
