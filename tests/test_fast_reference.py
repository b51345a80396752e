"""A reference too fast for the offset's flat map (trial finding M3): where neither the
y-solver nor the fixed-point iteration converges, the controllers refuse the reference at
that time instead of returning the last iterate (which is no solution: one more pass of the
map moved R_d by O(1)). Independent check, the NumPy reference's fixed-point iteration
(`reference.flat_reference`, 50 passes): at every refused time it does not converge either,
and where it converges the returned reference is its solution."""

from __future__ import annotations

import numpy as np
import pytest

import offsetquad as oq
from offsetquad import reference as ref

P = oq.Params.paper()   # the paper's r1 offset


@pytest.mark.parametrize("frequency", [0.6, 0.8, 1.2])
def test_a_too_fast_circle_is_refused_naming_the_time(frequency):
    c = oq.OffsetController(P, oq.Circle(3.0, frequency))
    with pytest.raises(ValueError, match=r"the flat reference at t = 0 must be defined, got none: the flat map with the offset .* did not converge"):
        c.reference(0.0)
    with pytest.raises(ValueError, match=r"at t = 0 .*flat map with the offset .* did not converge"):
        c.compute(0.0, oq.paper_initial_state(), 1e-3)
    with pytest.raises(ValueError, match=r"flat map with the offset .* did not converge"):
        oq.simulate(P, oq.OffsetController(P, oq.Circle(3.0, frequency)), 0.1, 1e-3)


@pytest.mark.parametrize("frequency", [0.6, 0.8, 1.2])
def test_refused_times_are_where_the_numpy_iteration_fails_too(frequency):
    """Over a period (100 times): both kinds occur; a refused time is one where the NumPy
    iteration also ran its 50 passes without converging; where NumPy converged, the returned
    R_d, Omega_d and thrust are its solution. Bound: NumPy stops at a change below 1e-15 per
    pass and the core's fallback accepts a last change below FALLBACK_TOL = 1e-9 (a
    contraction of at most ~0.9 leaves ~10x that), so 1e-7 on the unit-sized R_d and,
    relative, on Omega_d and the thrust; the y-solver's own answers agree to rounding."""
    traj = oq.Circle(3.0, frequency)
    c = oq.OffsetController(P, traj)
    refused, compared = 0, 0
    for t in np.arange(100) * 0.01 / frequency:
        try:
            numpy_map = ref.flat_reference(P, np.asarray(traj.derivatives(float(t))))
            converged = True
        except ValueError:   # its 50 passes did not converge
            converged = False
        try:
            got = c.reference(float(t))
        except ValueError:
            refused += 1
            assert not converged, f"t = {t}: refused where the NumPy iteration converged"
            continue
        if converged:
            compared += 1
            scale = 1.0 + np.abs(numpy_map["Omega_d"]).max()
            assert np.abs(got["R"] - numpy_map["R_d"]).max() <= 1e-7, t
            assert np.abs(got["Omega"] - numpy_map["Omega_d"]).max() <= 1e-7 * scale, t
            assert abs(got["thrust"] - numpy_map["thrust_d"]) <= 1e-7 * numpy_map["thrust_d"], t
    assert refused > 0 and compared > 50, (refused, compared)


def test_a_run_that_reaches_a_refused_time_stops_there_and_keeps_what_it_computed():
    """A minimum-snap path around the 3 m circle that speeds up (segments of 1.2 s down to
    0.25 s): the run follows it while the map converges and stops at the first refused time
    with a DivergenceError naming it, its result the samples before."""
    th = np.linspace(0.0, 4 * np.pi, 17)
    pts = np.stack([3 * np.cos(th), 3 * np.sin(th), np.zeros_like(th)], axis=1)
    times = np.cumsum(np.r_[0.0, np.linspace(1.2, 0.25, 16)])
    c = oq.OffsetController(P, oq.MinSnap(pts, times))
    with pytest.raises(oq.DivergenceError, match=r"the flat reference at t = \S+ must be defined, got none: the flat map with the offset .* did not converge") as e:
        oq.simulate(P, c, float(times[-1]), 1e-3, initial_state="reference")
    res = e.value.result
    t_fail = float(str(e.value).split("diverged at t = ")[1].split(" s")[0])
    assert 1.0 < t_fail < times[-1] and len(res.t) > 1000
    assert res.t[-1] < t_fail and np.all(np.isfinite(res.states))
    with pytest.raises(ValueError, match="flat map with the offset .* did not converge"):
        oq.OffsetController(P, oq.MinSnap(pts, times)).reference(t_fail)


def test_the_paper_circle_is_never_refused():
    c = oq.OffsetController(P, oq.Circle())
    for t in np.linspace(0.0, 1.0 / 0.3, 97):
        c.reference(float(t))
