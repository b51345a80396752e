"""The exact offset controller of control.md §7: the boundary-value flat map, the
feedback-free Omega_dot estimate and the hold compensation (`variant="exact"`)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import R1, R2, Line, rounding_bound

import offsetquad as oq


def _vee(W):
    return np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2


@pytest.mark.parametrize("offset", [R1, R2])
@pytest.mark.rounding
def test_exact_reference_is_dynamically_consistent(offset):
    """Omega_d and Omega_dot_d are the derivatives of R_d (the paper's map is off by 3e-2),
    and b3 is along F = G - m_Q d²/dt²(R_d r) at times between the Fourier samples."""
    p = oq.Params(offset=offset)
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3), gains=oq.Gains.exact(), variant="exact")
    h = 1e-4
    r = np.asarray(offset)
    for t in (0.0123, 0.77, 1.91, 3.14159):
        ref = [c.reference(t + k * h) for k in (-2, -1, 0, 1, 2)]
        R = [x["R"] for x in ref]
        R_dot = (R[0] - 8 * R[1] + 8 * R[3] - R[4]) / (12 * h)
        np.testing.assert_allclose(_vee(R[2].T @ R_dot), ref[2]["Omega"], atol=1e-8)
        Om = [x["Omega"] for x in ref]
        np.testing.assert_allclose((Om[0] - 8 * Om[1] + 8 * Om[3] - Om[4]) / (12 * h), ref[2]["Omega_dot"], atol=1e-6)
        # F from finite differences of the quadrotor position on the reference.
        xq = [x["x_quad"] for x in ref]
        a_q = (-xq[0] + 16 * xq[1] - 30 * xq[2] + 16 * xq[3] - xq[4]) / (12 * h * h)
        e3 = np.array([0, 0, p.gravity])
        F = p.quad_mass * (a_q + e3) + p.load_mass * (ref[2]["a_load"] + e3)
        b3 = R[2][:, 2]
        assert np.linalg.norm(np.cross(b3, F)) / np.linalg.norm(F) < 1e-6
        assert ref[2]["thrust"] == pytest.approx(F.dot(b3), rel=1e-6)
        # Rust and NumPy each: R r (3-term dots, 3), L q (1), two subtractions (2), on |x_L| + L.
        tol = rounding_bound(6, np.abs(ref[2]["x_load"]).max() + p.cable_length)
        assert np.max(np.abs(ref[2]["x_quad"] - (ref[2]["x_load"] - p.cable_length * ref[2]["q"] - R[2] @ r))) < tol


@pytest.mark.parametrize("offset", [R1, R2])
def test_on_the_exact_reference_the_controller_returns_the_exact_inverse_dynamics(offset):
    """From a state on the exact reference, (f, M) make the model's accelerations equal the
    reference's: a_L = x_L_ddot^d, Omega_dot = Omega_dot_d, f = f_d (to 1e-10)."""
    p = oq.Params(offset=offset)
    c = oq.OffsetController(p, oq.Circle(3.0, 0.3), gains=oq.Gains.exact(), variant="exact",
                            hold_compensation=False)
    for t in (0.5, 2.2, 3.0):
        ref = c.reference(t)
        s = oq.state(ref["x_load"], ref["v_load"], ref["q"], np.cross(ref["q"], ref["q_dot"]), ref["R"], ref["Omega"])
        c.reset()
        f, m = c.compute(t, s)
        d = oq.derivative(p, s, f, m)
        assert f == pytest.approx(ref["thrust"], rel=1e-10)
        np.testing.assert_allclose(d[3:6], ref["a_load"], atol=1e-10)
        np.testing.assert_allclose(d[21:24], ref["Omega_dot"], atol=1e-9)
        assert max(np.abs(c.errors["e_x"]).max(), np.abs(c.errors["e_R"]).max()) < 1e-12


@pytest.mark.parametrize("offset, expect", [(R1, 1.75e-6), (R2, 1.08e-6)])
def test_exact_controller_tracks_the_paper_circle_to_micrometres_and_falls_as_dt_squared(offset, expect):
    """control.md §7: from the paper's initial state with gains C1 at dt = 1 ms, 1.75e-6 m (r1)
    and 1.08e-6 m (r2) (paper: 0.0067 m and 1e-4 m); halving dt divides it by 4."""
    p = oq.Params(offset=offset)
    errs = []
    for dt in (1e-3, 5e-4):
        c = oq.OffsetController(p, oq.Circle(3.0, 0.3), gains=oq.Gains.exact(), variant="exact")
        res = oq.simulate(p, c, duration=40.0, dt=dt, record_every=max(1, round(1e-3 / dt)))
        errs.append(res.final_error)
    assert errs[0] < 1e-5 and errs[0] == pytest.approx(expect, rel=0.2), errs[0]
    assert 3.5 < errs[0] / errs[1] < 4.5, errs[0] / errs[1]
    paper = oq.simulate(p, oq.OffsetController(p, oq.Circle(3.0, 0.3), gains=oq.Gains.exact()), duration=40.0)
    assert paper.final_error > 1000 * errs[0]


def test_with_zero_offset_the_exact_variant_is_the_zero_offset_controller(rng):
    p = oq.Params(offset=(0.0, 0.0, 0.0))
    traj = oq.Circle(3.0, 0.25)
    for hold in (False, True):
        a = oq.simulate(p, oq.OffsetController(p, traj, variant="exact", hold_compensation=hold), duration=10.0)
        b = oq.simulate(p, oq.ZeroOffsetController(p, traj, hold_compensation=hold), duration=10.0)
        np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-10)


def test_hold_compensation_helps_the_zero_offset_controller_too():
    """With r = 0 the steady residual is the zero-order hold: O(dt) without, O(dt²) with.
    (From the paper's initial state a slow mode, time constant ~3.5 s, decays first: at
    40 s it still dominates, so the comparison is made after 80 s.)"""
    p = oq.Params(offset=(0.0, 0.0, 0.0))
    e = {}
    for hold in (False, True):
        c = oq.ZeroOffsetController(p, oq.Circle(3.0, 0.3), hold_compensation=hold)
        e[hold] = oq.simulate(p, c, duration=80.0, record_every=10).final_error
    assert e[True] < 0.15 * e[False], e


def test_exact_variant_refuses_non_periodic_references_with_a_clear_error():
    p = oq.Params.paper()

    with pytest.raises(ValueError, match="periodic"):
        oq.OffsetController(p, Line(), variant="exact")

    class PeriodicCircle:
        period = 1 / 0.3

        def derivatives(self, t):
            return oq.Circle(3.0, 0.3).derivatives(t)

    a = oq.OffsetController(p, PeriodicCircle(), variant="exact")
    b = oq.OffsetController(p, oq.Circle(3.0, 0.3), variant="exact")
    s = oq.paper_initial_state()
    np.testing.assert_allclose(a.compute(0.0, s)[1], b.compute(0.0, s)[1], atol=1e-12)


class _Periodic:
    """A periodic Python reference whose derivatives are `make(t)` (7, 3)."""
    period = 10.0

    def __init__(self, make):
        self.make = make

    def derivatives(self, t):
        return self.make(t)


def _free_fall(t):
    d = np.zeros((7, 3))
    d[0] = [np.cos(2 * np.pi * t / 10), 0.0, 1.0]
    d[2] = [0.0, 0.0, -9.81]          # ẍ_L + g e3 = 0: the cable direction is undefined
    return d


def _not_finite(t):
    d = np.zeros((7, 3))
    d[3, 1] = np.nan
    return d


@pytest.mark.parametrize("make,cause", [
    (_free_fall, r"free fall: the load's ẍ_L\^d \+ g e3 = \[0, 0, 0\]"),
    (_not_finite, r"the trajectory's derivative x_L\^\(3\) = \[0, NaN, 0\] is not finite"),
])
def test_exact_variant_refuses_a_reference_the_map_cannot_start_from_with_its_cause(make, cause):
    """The exact map starts from the §1 map at each sample: where that is refused, building
    the exact variant says so with the §1 refusal's cause (as the paper variant's compute
    does), not a wrong cause or a debug dump of NaN vectors."""
    p, traj = oq.Params.paper(), _Periodic(make)
    with pytest.raises(ValueError, match=r"^the flat reference at t = 0 must be defined, got none: " + cause):
        oq.OffsetController(p, traj, variant="exact")
    with pytest.raises(ValueError, match=r"must be defined, got none: " + cause):
        oq.OffsetController(p, traj, variant="paper").compute(0.0, oq.paper_initial_state())
