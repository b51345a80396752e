"""Trajectories from data: :func:`sampled_trajectory` turns samples of a desired load path
into a trajectory with the seven derivatives the flat feed-forward needs."""

from __future__ import annotations

from typing import Optional

import numpy as np

from . import _core
from .state import as_bool, check_finite_entries, real_array

__all__ = ["sampled_trajectory", "SplineTrajectory"]


def sampled_trajectory(t, x, periodic: bool = True, harmonics: Optional[int] = None):
    """A desired load trajectory from samples ``x (M, 3)`` (m, world) at times ``t (M,)`` (s).

    ``periodic=True``: the samples are one period on a uniform grid ``t0 + j P/M`` (without
    the repeated end point). The path is the trigonometric interpolant of the samples (FFT),
    returned as a native :class:`offsetquad.Fourier` with exact derivatives and a period, so
    it runs at full speed and works with ``variant="exact"``. ``harmonics`` keeps the first
    K harmonics (default: all below Nyquist) to smooth noisy data.

    ``periodic=False``: a degree-7 interpolating B-spline (needs SciPy), continuous up to the
    6th derivative, as a Python trajectory (:class:`SplineTrajectory`); times outside the
    samples raise ``ValueError``.

    ``t`` and ``x`` must have a real dtype, ``periodic`` be a bool and ``harmonics`` an int
    (or NumPy integer): other types raise ``TypeError`` naming the argument.
    """
    t = real_array("t", t)      # TypeError naming the argument for bool/complex/str/object
    x = real_array("x", x)
    periodic = as_bool("periodic", periodic)
    if t.ndim != 1 or x.shape != (t.size, 3):
        raise ValueError(f"t must have shape (M,) and x shape (M, 3), got {t.shape} and {x.shape}")
    check_finite_entries("t", t)
    check_finite_entries("x", x)
    if t.size < 8:
        raise ValueError(f"t must have at least 8 samples, got {t.size}")
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise ValueError("t must be strictly increasing")
    if not periodic:
        return SplineTrajectory(t, x)
    h = dt.mean()
    if np.max(np.abs(dt - h)) > 1e-9 * max(1.0, abs(t[-1])):
        raise ValueError("periodic samples must be on a uniform grid t0 + j P / M")
    m = t.size
    # One period without its repeated end point: with it (np.linspace(0, P, M), the usual
    # grid) the series would take a period of P + P/(M - 1) and be silently wrong.
    scale = float(np.ptp(x, axis=0).max())
    if scale > 0 and np.abs(x[-1] - x[0]).max() <= 1e-9 * scale < np.abs(x[1] - x[0]).max():
        raise ValueError(f"x[-1] repeats x[0] (the end point of the period, t = {float(t[-1])!r}): periodic samples are "
                         f"one period without the repeated end point; drop the last sample (e.g. "
                         f"np.linspace(t0, t0 + P, M, endpoint=False))")
    period = m * h
    spec = np.fft.rfft(x, axis=0)
    k_max = (m - 1) // 2  # harmonics strictly below Nyquist
    if harmonics is not None:
        k_max = _core.as_int("harmonics", harmonics, 1, k_max)   # bool/float: TypeError
    k = np.arange(1, k_max + 1)[:, None]
    a = 2.0 * spec[1:k_max + 1].real / m
    b = -2.0 * spec[1:k_max + 1].imag / m
    phi = 2.0 * np.pi * k * t[0] / period  # shift the series from t0 to 0
    cos = a * np.cos(phi) - b * np.sin(phi)
    sin = a * np.sin(phi) + b * np.cos(phi)
    # Harmonics at rounding level would be amplified by (k w)^6 in the 6th derivative:
    # drop them, and trim the trailing empty ones.
    amp = np.hypot(np.linalg.norm(cos, axis=1), np.linalg.norm(sin, axis=1))
    keep = amp > 1e-12 * max(amp.max(initial=0.0), np.abs(x).max(), 1e-300)
    cos[~keep] = 0.0
    sin[~keep] = 0.0
    last = int(np.nonzero(keep)[0].max()) + 1 if keep.any() else 0
    cos, sin = cos[:last], sin[:last]
    return _core.Fourier(period, spec[0].real / m, np.ascontiguousarray(cos), np.ascontiguousarray(sin))


class SplineTrajectory:
    """A degree-7 interpolating B-spline through samples (see :func:`sampled_trajectory`).

    ``derivatives(t)`` returns the (7, 3) array of x_L^d and its derivatives to order 6
    (m/s^k, world). Not periodic, so the exact variant refuses it.
    """

    def __init__(self, t: np.ndarray, x: np.ndarray) -> None:
        try:
            from scipy.interpolate import make_interp_spline
        except ImportError as exc:  # pragma: no cover - scipy is a test extra
            raise ImportError("sampled_trajectory(periodic=False) needs SciPy: pip install 'offsetquad[spline]'") from exc
        self._spline = make_interp_spline(t, x, k=7)
        self._derivs = [self._spline.derivative(n) for n in range(1, 7)]
        self.t_min, self.t_max = float(t[0]), float(t[-1])

    def derivatives(self, t: float) -> np.ndarray:
        t = _core.as_real("t", t)
        if not (self.t_min <= t <= self.t_max):
            raise ValueError(f"t = {t} s is outside the sampled interval [{self.t_min}, {self.t_max}]")
        out = np.empty((7, 3))
        out[0] = self._spline(t)
        for n, d in enumerate(self._derivs, start=1):
            out[n] = d(t)
        return out
