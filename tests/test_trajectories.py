"""User trajectories from data: a periodic sampled path (trigonometric interpolation, native
Fourier series) and a non-periodic one (degree-7 spline) give the exact derivatives of the
path they sample, and drive the controllers like the analytic trajectories."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import offsetquad as oq


def test_sampled_circle_is_the_analytic_circle_with_all_seven_derivatives():
    f = 0.3
    period = 1 / f
    t = 0.7 + np.arange(64) * period / 64
    circle = oq.Circle(3.0, f)
    traj = oq.sampled_trajectory(t, circle.position(t))
    assert isinstance(traj, oq.Fourier) and traj.period == pytest.approx(period)
    for tt in (0.0, 0.123, 2.5, 9.9):
        np.testing.assert_allclose(traj.derivatives(tt), circle.derivatives(tt), atol=1e-10)


def test_a_sampled_circle_drives_both_controller_variants_like_the_analytic_one():
    p = oq.Params.paper()
    f = 0.3
    t = np.arange(32) * (1 / f) / 32
    traj = oq.sampled_trajectory(t, oq.Circle(3.0, f).position(t))
    a = oq.simulate(p, oq.OffsetController(p, traj), duration=40.0)
    b = oq.simulate(p, oq.OffsetController(p, oq.Circle(3.0, f)), duration=40.0)
    # Rounding-level differences grow through the violent transient near 2.5 s (the loop is
    # very sensitive there), so compare the first 2 s tightly and the final error.
    np.testing.assert_allclose(a.states[a.t < 2.0], b.states[b.t < 2.0], atol=1e-9)
    assert a.final_error == pytest.approx(b.final_error, rel=1e-3)
    e = oq.simulate(p, oq.OffsetController(p, traj, gains=oq.Gains.exact(), variant="exact"), duration=40.0)
    assert e.final_error < 5e-6


def test_spline_through_a_degree_seven_polynomial_reproduces_its_derivatives():
    t = np.linspace(0.0, 4.0, 40)
    coef = np.array([[0.1, -0.2, 0.05], [0.3, 0.1, -0.1], [0.0, 0.02, 0.01], [1e-3, -2e-3, 5e-4]])

    def poly(tt, n=0):
        out = np.zeros(3)
        for j, c in enumerate(coef):
            p = j * 2 + 1  # powers 1, 3, 5, 7
            if p >= n:
                out += c * np.prod(np.arange(p - n + 1, p + 1)) * tt ** (p - n)
        return out

    traj = oq.sampled_trajectory(t, np.array([poly(tt) for tt in t]), periodic=False)
    for tt in (0.5, 1.7, 3.2):
        d = traj.derivatives(tt)
        for n in range(7):
            np.testing.assert_allclose(d[n], poly(tt, n), atol=1e-7 * 10 ** n, err_msg=f"order {n}")
    with pytest.raises(ValueError, match="outside the sampled interval"):
        traj.derivatives(5.0)
    with pytest.raises(ValueError, match="periodic"):
        oq.OffsetController(oq.Params.paper(), traj, variant="exact")


@pytest.mark.parametrize("t, x, message", [
    (np.arange(5.0), np.zeros((5, 3)), "at least 8 samples"),
    (np.arange(10.0), np.zeros((10, 2)), "shape (M, 3)"),
    (np.r_[0.0, 2.0, np.arange(3.0, 11.0)], np.zeros((10, 3)), "uniform grid"),
    (np.arange(10.0)[::-1], np.zeros((10, 3)), "strictly increasing"),
    (np.arange(10.0), np.full((10, 3), np.nan), "finite"),
])
def test_bad_samples_are_refused(t, x, message):
    with pytest.raises(ValueError) as info:
        oq.sampled_trajectory(t, x)
    assert message in str(info.value)


def test_fourier_validates_its_coefficients():
    with pytest.raises(ValueError, match="period must be finite and > 0"):
        oq.Fourier(0.0, (0, 0, 0), np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="as many as cos"):
        oq.Fourier(1.0, (0, 0, 0), np.zeros((2, 3)), np.zeros((1, 3)))


# Review: every argument of sampled_trajectory goes through the package's one conversion
# path (state.real_array / as_bool, _core.as_int / as_real): a wrong type is a TypeError
# naming the argument, never a silent cast (complex -> real part, bool -> 0/1, "yes" -> True).
# Class search: `grep -n "asarray\|isinstance\|float(\|int(" python/offsetquad/trajectories.py`.
_T = np.arange(16) * 0.25
_X = np.stack([np.cos(_T), np.sin(_T), 0 * _T], axis=1)


@pytest.mark.parametrize("kw, name", [
    ({"harmonics": True}, "harmonics"), ({"harmonics": np.bool_(True)}, "harmonics"),
    ({"harmonics": 2.0}, "harmonics"), ({"harmonics": "2"}, "harmonics"),
    ({"x": _X.astype(bool)}, "x"), ({"x": _X.astype(complex)}, "x"),
    ({"x": _X.astype(str)}, "x"), ({"x": _X.astype(object)}, "x"), ({"x": [[1, 2, "a"]] * 16}, "x"),
    ({"t": True}, "t"), ({"t": _T.astype(complex)}, "t"), ({"t": _T.astype(str)}, "t"),
    ({"t": None}, "t"), ({"periodic": "no"}, "periodic"), ({"periodic": 1}, "periodic"),
    ({"periodic": None}, "periodic"),
])
def test_bad_argument_types_are_type_errors_naming_the_argument(kw, name):
    args = {"t": _T, "x": _X, **kw}
    with warnings.catch_warnings():
        warnings.simplefilter("error")             # no ComplexWarning instead of the error
        with pytest.raises(TypeError, match=rf"^{name}\b"):
            oq.sampled_trajectory(**args)


def test_harmonics_range_and_numpy_integers():
    with pytest.raises(ValueError, match=r"harmonics.*\[1, 7\]"):
        oq.sampled_trajectory(_T, _X, harmonics=8)
    a = oq.sampled_trajectory(_T, _X, harmonics=np.int64(1))
    b = oq.sampled_trajectory(_T, _X, harmonics=1, periodic=np.bool_(True))
    assert np.array_equal(a.derivatives(0.3), b.derivatives(0.3))


def test_spline_time_is_a_real_number():
    spline = oq.sampled_trajectory(_T, _X, periodic=False)
    for bad in (True, 1j, "1", None):
        with pytest.raises(TypeError, match="^t "):
            spline.derivatives(bad)


@pytest.mark.parametrize("m", [16, 101])
def test_periodic_samples_with_the_repeated_end_point_are_refused_not_fitted_wrong(m):
    """np.linspace(0, P, M) repeats the start at the end: fitted as one period it would give
    a period of P + P/(M - 1) and a velocity off by that much, silently (new-user trial).
    It is refused; the same grid without the end point gives the analytic circle."""
    period = 10.0
    path = lambda t: np.c_[np.cos(2 * np.pi * t / period), np.sin(2 * np.pi * t / period), np.ones_like(t)]  # noqa: E731
    t = np.linspace(0.0, period, m)
    with pytest.raises(ValueError, match=r"^x\[-1\] repeats x\[0\] \(the end point of the period, t = 10\.0\)"):
        oq.sampled_trajectory(t, path(t))
    t = np.linspace(0.0, period, m, endpoint=False)
    traj = oq.sampled_trajectory(t, path(t))
    assert traj.period == pytest.approx(period, rel=1e-12)
    np.testing.assert_allclose(traj.derivatives(0.0)[1], [0.0, 2 * np.pi / period, 0.0], atol=1e-9)
    # A path at rest (every sample the same) is no end point repeated: it is accepted.
    still = oq.sampled_trajectory(t, np.ones((m, 3)))
    np.testing.assert_allclose(still.derivatives(1.0)[0], [1.0, 1.0, 1.0], atol=1e-12)
